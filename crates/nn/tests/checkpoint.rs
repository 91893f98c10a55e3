//! safetensors checkpoints: bit-identical round trips, and an error (never a panic) for a truncated
//! file, a wrong shape, a missing name, an unknown name, a wrong dtype and a garbage header.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::*;

fn model(seed: u64) -> (ParamStore, Mlp) {
    let mut store = ParamStore::new();
    let mlp = Mlp::new(
        &mut store,
        "actor",
        &[5, 7, 3],
        Activation::Elu,
        Init::TorchDefault,
        Init::TorchDefault,
        &mut ChaCha8Rng::seed_from_u64(seed),
    );
    store.add("std", Tensor::full([3], 1.0));
    (store, mlp)
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("wary-nn-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn round_trip_is_bit_identical_with_optimizer_state() {
    let (store, _) = model(1);
    let mut adam = Adam::new(AdamConfig::default(), &store);
    let mut s2 = store.clone();
    let mut grads = Grads::zeros_like(&store);
    grads
        .get_mut(ParamId::clone(&store.id("actor.0.weight").unwrap()))
        .data_mut()
        .fill(0.3);
    adam.step(&mut s2, &grads);
    adam.set_lr(3.3e-4);
    let mut c = Checkpoint::new();
    c.insert_params("model", &s2);
    adam.save_into(&mut c, "optim", &s2);
    c.set_meta("iteration", "17");
    let path = tmp("round.safetensors");
    c.save(&path).unwrap();
    assert!(
        !path.with_extension("safetensors.tmp").exists(),
        "temp file left behind"
    );

    let back = Checkpoint::load(&path).unwrap();
    let (mut s3, _) = model(2);
    back.load_params("model", &mut s3).unwrap();
    for ((_, n, a), (_, _, b)) in s2.iter().zip(s3.iter()) {
        let same = a
            .data()
            .iter()
            .zip(b.data())
            .all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same, "{n} differs after the round trip");
    }
    let mut adam2 = Adam::new(AdamConfig::default(), &s3);
    adam2.load_from(&back, "optim", &s3).unwrap();
    assert_eq!(adam2.steps(), 1);
    assert_eq!(adam2.lr().to_bits(), 3.3e-4f32.to_bits());
    assert_eq!(back.meta_parse::<u64>("iteration").unwrap(), 17);
    // the next step of both optimizers is identical
    let (mut a, mut b) = (s2.clone(), s3.clone());
    adam.step(&mut a, &grads);
    adam2.step(&mut b, &grads);
    for ((_, _, x), (_, _, y)) in a.iter().zip(b.iter()) {
        assert_eq!(x, y);
    }
    assert_eq!(back.metadata(), c.metadata());
    assert_eq!(
        back.names().collect::<Vec<_>>(),
        c.names().collect::<Vec<_>>()
    );
}

#[test]
fn truncated_file_is_an_error_naming_the_file() {
    let (store, _) = model(1);
    let path = tmp("trunc.safetensors");
    save_params(&path, &store).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    for cut in [0, 4, 8, 20, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let err = Checkpoint::load(&path).unwrap_err();
        assert!(matches!(err, Error::Format { .. }), "cut {cut}: {err}");
        assert!(err.to_string().contains("trunc.safetensors"), "{err}");
    }
}

#[test]
fn garbage_header_is_an_error() {
    let path = tmp("garbage.safetensors");
    let mut bytes = 40u64.to_le_bytes().to_vec();
    bytes.extend_from_slice(b"{ this is not json at all, not at all !!}");
    std::fs::write(&path, &bytes).unwrap();
    assert!(matches!(Checkpoint::load(&path), Err(Error::Format { .. })));
    std::fs::write(&path, u64::MAX.to_le_bytes()).unwrap();
    assert!(matches!(Checkpoint::load(&path), Err(Error::Format { .. })));
}

#[test]
fn wrong_shape_missing_and_unknown_names_are_errors_naming_the_tensor() {
    let (store, _) = model(1);
    let path = tmp("shape.safetensors");
    let mut c = Checkpoint::new();
    c.insert_params("", &store);
    c.insert("actor.2.bias", Tensor::zeros([4]));
    c.save(&path).unwrap();
    let (mut other, _) = model(3);
    let before = other.clone();
    let err = load_params(&path, &mut other).unwrap_err();
    assert!(
        matches!(&err, Error::ShapeMismatch { name, .. } if name == "actor.2.bias"),
        "{err}"
    );
    // nothing was copied
    for ((_, _, a), (_, _, b)) in other.iter().zip(before.iter()) {
        assert_eq!(a, b);
    }

    let mut c = Checkpoint::new();
    c.insert_params("", &store);
    let mut missing = c.clone();
    let mut m2 = Checkpoint::new();
    for n in missing
        .names()
        .filter(|n| *n != "std")
        .map(String::from)
        .collect::<Vec<_>>()
    {
        m2.insert(n.clone(), missing.get(&n).unwrap().clone());
    }
    missing = m2;
    let err = missing.load_params("", &mut other).unwrap_err();
    assert!(
        matches!(&err, Error::MissingTensor { name, .. } if name == "std"),
        "{err}"
    );

    c.insert("critic.0.weight", Tensor::zeros([1]));
    let err = c.load_params("", &mut other).unwrap_err();
    assert!(
        matches!(&err, Error::UnexpectedTensor { name, .. } if name == "critic.0.weight"),
        "{err}"
    );
}

#[test]
fn an_overlay_copies_its_tensors_and_keeps_the_rest() {
    let (src, _) = model(1);
    let (mut dst, _) = model(2);
    let before = dst.clone();
    let mut c = Checkpoint::new();
    c.insert("std", Tensor::full([3], 0.5));
    c.overlay_params(&mut dst).unwrap();
    for ((_, n, a), (_, _, b)) in dst.iter().zip(before.iter()) {
        if n == "std" {
            assert_eq!(a.data(), &[0.5; 3]);
        } else {
            assert_eq!(a, b, "{n} changed");
        }
    }
    // an unknown name or a wrong shape is an error, and nothing is copied
    let snapshot = dst.clone();
    let mut bad = Checkpoint::new();
    bad.insert_params("", &src);
    bad.insert("actor.2.bias", Tensor::zeros([4]));
    let err = bad.overlay_params(&mut dst).unwrap_err();
    assert!(
        matches!(&err, Error::ShapeMismatch { name, .. } if name == "actor.2.bias"),
        "{err}"
    );
    let mut bad = Checkpoint::new();
    bad.insert("critic.0.weight", Tensor::zeros([1]));
    let err = bad.overlay_params(&mut dst).unwrap_err();
    assert!(
        matches!(&err, Error::UnexpectedTensor { name, .. } if name == "critic.0.weight"),
        "{err}"
    );
    for ((_, _, a), (_, _, b)) in dst.iter().zip(snapshot.iter()) {
        assert_eq!(a, b);
    }
}

#[test]
fn wrong_dtype_is_an_error() {
    use safetensors::{Dtype, tensor::TensorView};
    let data = [0u8; 8];
    let v = TensorView::new(Dtype::F64, vec![1], &data).unwrap();
    let bytes = safetensors::serialize([("std", v)], None).unwrap();
    let err = Checkpoint::from_bytes(&bytes, std::path::Path::new("x.safetensors")).unwrap_err();
    assert!(
        matches!(&err, Error::DtypeMismatch { name, .. } if name == "std"),
        "{err}"
    );
}

#[test]
fn reduced_storage_round_trips_within_its_precision() {
    use wary_nn::Storage;
    let mut r = ChaCha8Rng::seed_from_u64(11);
    let w = Tensor::uniform([6, 5], -3.0, 3.0, &mut r);
    let b = Tensor::uniform([5], -0.5, 0.5, &mut r);
    let zero_row = Tensor::zeros([2, 3]);
    let dir = std::env::temp_dir().join(format!("wary-storage-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut sizes = Vec::new();
    for (storage, rel) in [
        (Storage::F32, 0.0f32),
        (Storage::F16, 1.0 / 2048.0),
        (Storage::BF16, 1.0 / 256.0),
    ] {
        let mut c = Checkpoint::new();
        c.insert("w", w.clone());
        c.insert("b", b.clone());
        c.set_storage(storage);
        let path = dir.join(format!("{storage:?}.safetensors"));
        c.save(&path).unwrap();
        sizes.push(std::fs::metadata(&path).unwrap().len());
        let back = Checkpoint::load(&path).unwrap();
        for (name, t) in [("w", &w), ("b", &b)] {
            let got = back.get(name).unwrap();
            assert_eq!(got.dims(), t.dims());
            for (g, x) in got.data().iter().zip(t.data()) {
                assert!(
                    (g - x).abs() <= rel * x.abs(),
                    "{storage:?} {name}: {g} vs {x}"
                );
            }
        }
        assert_eq!(back.names().count(), 2);
    }
    // int8 rows: error ≤ row max / 254; vectors stay f32; an all-zero row survives exactly
    let mut c = Checkpoint::new();
    c.insert("w", w.clone());
    c.insert("b", b.clone());
    c.insert("z", zero_row.clone());
    c.set_storage(Storage::I8Rows);
    let path = dir.join("i8.safetensors");
    c.save(&path).unwrap();
    let back = Checkpoint::load(&path).unwrap();
    assert_eq!(back.names().collect::<Vec<_>>(), ["b", "w", "z"]);
    assert_eq!(back.get("b").unwrap(), &b);
    assert_eq!(back.get("z").unwrap(), &zero_row);
    for (rg, rx) in back
        .get("w")
        .unwrap()
        .data()
        .chunks_exact(5)
        .zip(w.data().chunks_exact(5))
    {
        let max = rx.iter().fold(0.0f32, |m, x| m.max(x.abs()));
        for (g, x) in rg.iter().zip(rx) {
            assert!(
                (g - x).abs() <= max / 254.0 * 1.0001,
                "{g} vs {x} (row max {max})"
            );
        }
    }
    // f16 halves the payload of f32
    assert!(sizes[1] < sizes[0] && sizes[2] == sizes[1], "{sizes:?}");
    // an int8 tensor without its scales is an error naming both
    let mut bad = std::fs::read(&path).unwrap();
    let text = String::from_utf8_lossy(&bad).to_string();
    let at = text.find("w.qscale").unwrap();
    bad[at] = b'x';
    let err = Checkpoint::from_bytes(&bad, std::path::Path::new("bad.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("bad.safetensors") && err.contains("w.qscale"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
