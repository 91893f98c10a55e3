//! Contract: event files use TFRecord framing (u64 length, masked CRC32C of the length, data, masked
//! CRC32C of the data) around `Event` protos that TensorBoard reads.

use wary_rl::tensorboard::{EventWriter, encode_event, masked_crc32c, tfrecord};

#[test]
fn crc32c_check_value_and_mask() {
    // CRC-32C check value (RFC 3720 / iSCSI): crc32c("123456789") = 0xE3069283.
    assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
    let c = 0xE306_9283u32;
    // masked = ((c >> 15) | (c << 17)) + 0xa282ead8, written out as in TensorFlow's crc32c.h.
    #[allow(clippy::manual_rotate)] // spelled as the spec writes it
    let masked = ((c >> 15) | (c << 17)).wrapping_add(0xa282_ead8);
    assert_eq!(masked_crc32c(b"123456789"), masked);
}

#[test]
fn first_record_header_matches_tensorflow_files() {
    // Every TensorFlow event file starts with the 24-byte `file_version` event, framed as
    // 18 00 00 00 00 00 00 00 a3 7f 4b 22 (length 24, then its masked CRC32C).
    let ev = encode_event(1.5e9, 0, Some("brain.Event:2"), &[]);
    assert_eq!(ev.len(), 24);
    let rec = tfrecord(&ev);
    assert_eq!(
        &rec[..12],
        &[0x18, 0, 0, 0, 0, 0, 0, 0, 0xa3, 0x7f, 0x4b, 0x22]
    );
}

fn varint(b: &[u8], i: &mut usize) -> u64 {
    let (mut v, mut s) = (0u64, 0);
    loop {
        let x = b[*i];
        *i += 1;
        v |= ((x & 0x7f) as u64) << s;
        if x < 0x80 {
            return v;
        }
        s += 7;
    }
}

#[test]
fn written_file_parses_back() {
    let dir = std::env::temp_dir().join(format!("wary-tb-{}", std::process::id()));
    let mut w = EventWriter::create(&dir).unwrap();
    w.scalars(42, &[("Train/mean_reward", -1.25), ("Loss/kl", 0.5)])
        .unwrap();
    let bytes = std::fs::read(w.path()).unwrap();
    let mut recs = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let len = u64::from_le_bytes(bytes[i..i + 8].try_into().unwrap()) as usize;
        let lcrc = u32::from_le_bytes(bytes[i + 8..i + 12].try_into().unwrap());
        assert_eq!(lcrc, masked_crc32c(&bytes[i..i + 8]));
        let data = &bytes[i + 12..i + 12 + len];
        let dcrc = u32::from_le_bytes(bytes[i + 12 + len..i + 16 + len].try_into().unwrap());
        assert_eq!(dcrc, masked_crc32c(data));
        recs.push(data.to_vec());
        i += 16 + len;
    }
    assert_eq!(recs.len(), 2);
    // Decode the summary event by hand: wall_time (1, fixed64), step (2, varint), summary (5).
    let d = &recs[1];
    assert_eq!(d[0], 0x09);
    let mut j = 9;
    assert_eq!(d[j], 0x10);
    j += 1;
    assert_eq!(varint(d, &mut j), 42);
    assert_eq!(d[j], 0x2a);
    j += 1;
    let slen = varint(d, &mut j) as usize;
    let summary = &d[j..j + slen];
    let mut k = 0;
    let mut values = Vec::new();
    while k < summary.len() {
        assert_eq!(summary[k], 0x0a);
        k += 1;
        let vlen = varint(summary, &mut k) as usize;
        let v = &summary[k..k + vlen];
        k += vlen;
        assert_eq!(v[0], 0x0a);
        let mut m = 1;
        let tlen = varint(v, &mut m) as usize;
        let tag = std::str::from_utf8(&v[m..m + tlen]).unwrap().to_string();
        m += tlen;
        assert_eq!(v[m], 0x15);
        let val = f32::from_le_bytes(v[m + 1..m + 5].try_into().unwrap());
        values.push((tag, val));
    }
    assert_eq!(
        values,
        vec![
            ("Train/mean_reward".to_string(), -1.25),
            ("Loss/kl".to_string(), 0.5)
        ]
    );
    let _ = std::fs::remove_dir_all(&dir);
}
