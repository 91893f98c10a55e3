//! safetensors checkpoints: named f32 tensors plus string metadata, written atomically.
//!
//! Files are plain safetensors, so `safetensors.torch.load_file(path)` returns the same names and
//! values in Python (parameter names follow PyTorch's `state_dict` keys; see [`crate::layers`]).
//!
//! # Storage
//! Tensors are f32 in memory; [`Checkpoint::set_storage`] chooses how they are written
//! ([`Storage`]): f32 (exact, the default), f16 or bf16 (half the size; PyTorch loads them as such),
//! or per-row int8 for tensors of rank ≥ 2 (a quarter of the size: `name` holds `I8` values and
//! `name.qscale` the f32 scale of each row of the last dimension, `w ≈ q · scale`; lower-rank tensors
//! stay f32). Reading accepts all of them and returns f32 (`.qscale` entries are folded back into
//! their tensor). In PyTorch: `w = sd[n].float() * sd[n + ".qscale"].unsqueeze(-1)`.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::params::ParamStore;
use crate::{Error, Result, Tensor};

/// How [`Checkpoint::save`] writes the tensors (see the [module docs](self)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Storage {
    /// f32: exact.
    #[default]
    F32,
    /// IEEE half precision (round to nearest even): relative error ≤ 2⁻¹¹, range ±65504.
    F16,
    /// bfloat16: relative error ≤ 2⁻⁸, the f32 range.
    BF16,
    /// Symmetric int8 per row of the last dimension for rank ≥ 2 (error ≤ row max / 254), f32 for
    /// the rest.
    I8Rows,
}

/// Suffix of the per-row scales of an [`Storage::I8Rows`] tensor.
pub const QSCALE_SUFFIX: &str = ".qscale";

/// A set of named tensors and metadata, as stored in one safetensors file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    tensors: BTreeMap<String, Tensor>,
    meta: BTreeMap<String, String>,
    path: PathBuf,
    storage: Storage,
}

impl Checkpoint {
    /// An empty checkpoint.
    pub fn new() -> Self {
        Self::default()
    }

    /// Write the tensors as `storage` from now on (reading always yields f32).
    pub fn set_storage(&mut self, storage: Storage) {
        self.storage = storage;
    }

    /// The file this checkpoint was read from or last written to (empty if neither).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Add (or replace) a tensor.
    pub fn insert(&mut self, name: impl Into<String>, t: Tensor) {
        self.tensors.insert(name.into(), t);
    }

    /// Add every parameter of `store` under `{prefix}.{name}` (or `{name}` for an empty prefix).
    pub fn insert_params(&mut self, prefix: &str, store: &ParamStore) {
        for (_, name, t) in store.iter() {
            self.insert(crate::params::join(prefix, name), t.clone());
        }
    }

    /// Set a metadata entry.
    pub fn set_meta(&mut self, key: impl Into<String>, value: impl Into<String>) {
        self.meta.insert(key.into(), value.into());
    }

    /// A metadata entry.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.meta.get(key).map(String::as_str)
    }

    /// All metadata.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.meta
    }

    /// A metadata entry parsed with `FromStr`; the error names the key.
    pub fn meta_parse<T: std::str::FromStr>(&self, key: &str) -> Result<T>
    where
        T::Err: std::fmt::Display,
    {
        let raw = self.meta(key).ok_or_else(|| Error::Metadata {
            path: self.path.clone(),
            key: key.into(),
            reason: "missing".into(),
        })?;
        raw.parse().map_err(|e: T::Err| Error::Metadata {
            path: self.path.clone(),
            key: key.into(),
            reason: format!("cannot parse {raw:?}: {e}"),
        })
    }

    /// A tensor by name.
    pub fn get(&self, name: &str) -> Option<&Tensor> {
        self.tensors.get(name)
    }

    /// Names of all tensors, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// A tensor that must exist with the given dimensions; the error names it.
    pub fn tensor_shaped(&self, name: &str, dims: &[usize]) -> Result<&Tensor> {
        let t = self.tensors.get(name).ok_or_else(|| Error::MissingTensor {
            path: self.path.clone(),
            name: name.into(),
        })?;
        if t.dims() != dims {
            return Err(Error::ShapeMismatch {
                path: self.path.clone(),
                name: name.into(),
                expected: dims.to_vec(),
                found: t.dims().to_vec(),
            });
        }
        Ok(t)
    }

    /// Copy every parameter of `store` from `{prefix}.{name}`. All names and shapes are checked before
    /// anything is copied, so on error the store is unchanged. Tensors under `prefix` that the store
    /// does not know are an error too.
    pub fn load_params(&self, prefix: &str, store: &mut ParamStore) -> Result<()> {
        let mut found = Vec::with_capacity(store.len());
        for (id, name, t) in store.iter() {
            let key = crate::params::join(prefix, name);
            found.push((id, self.tensor_shaped(&key, t.dims())?));
        }
        let dotted = if prefix.is_empty() {
            String::new()
        } else {
            format!("{prefix}.")
        };
        for key in self.tensors.keys() {
            if let Some(rest) = key.strip_prefix(&dotted)
                && store.id(rest).is_none()
                && (prefix.is_empty() || !rest.is_empty())
            {
                // With an empty prefix every tensor must be a parameter; with a prefix, only those under it.
                return Err(Error::UnexpectedTensor {
                    path: self.path.clone(),
                    name: key.clone(),
                });
            }
        }
        for (id, t) in found {
            store.get_mut(id).data_mut().copy_from_slice(t.data());
        }
        Ok(())
    }

    /// Copy every tensor of this checkpoint into the parameter of `store` with the same name,
    /// leaving the others as they are (a partial checkpoint laid over a full network). All names
    /// and shapes are checked before anything is copied; a tensor the store does not know is an
    /// error.
    pub fn overlay_params(&self, store: &mut ParamStore) -> Result<()> {
        let mut found = Vec::with_capacity(self.tensors.len());
        for name in self.tensors.keys() {
            let id = store.id(name).ok_or_else(|| Error::UnexpectedTensor {
                path: self.path.clone(),
                name: name.clone(),
            })?;
            found.push((id, self.tensor_shaped(name, store.get(id).dims())?));
        }
        for (id, t) in found {
            store.get_mut(id).data_mut().copy_from_slice(t.data());
        }
        Ok(())
    }

    /// Serialize to safetensors bytes, the tensors stored as [`Checkpoint::set_storage`] chose.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let le32 = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let mut bytes: Vec<(String, Dtype, Vec<u8>, Vec<usize>)> = Vec::new();
        for (n, t) in &self.tensors {
            let dims = t.dims().to_vec();
            let d = t.data();
            match self.storage {
                Storage::F32 => bytes.push((n.clone(), Dtype::F32, le32(d), dims)),
                Storage::F16 => bytes.push((
                    n.clone(),
                    Dtype::F16,
                    d.iter()
                        .flat_map(|&x| half::f16::from_f32(x).to_le_bytes())
                        .collect(),
                    dims,
                )),
                Storage::BF16 => bytes.push((
                    n.clone(),
                    Dtype::BF16,
                    d.iter()
                        .flat_map(|&x| half::bf16::from_f32(x).to_le_bytes())
                        .collect(),
                    dims,
                )),
                Storage::I8Rows if dims.len() >= 2 && !d.is_empty() => {
                    let cols = dims[dims.len() - 1].max(1);
                    let mut q = Vec::with_capacity(d.len());
                    let mut scales = Vec::with_capacity(d.len() / cols);
                    for row in d.chunks_exact(cols) {
                        let max = row.iter().fold(0.0f32, |m, &x| m.max(x.abs()));
                        let scale = if max > 0.0 { max / 127.0 } else { 1.0 };
                        scales.push(scale);
                        q.extend(
                            row.iter()
                                .map(|&x| (x / scale).round().clamp(-127.0, 127.0) as i8 as u8),
                        );
                    }
                    let srows = vec![scales.len()];
                    bytes.push((
                        format!("{n}{QSCALE_SUFFIX}"),
                        Dtype::F32,
                        le32(&scales),
                        srows,
                    ));
                    bytes.push((n.clone(), Dtype::I8, q, dims));
                }
                Storage::I8Rows => bytes.push((n.clone(), Dtype::F32, le32(d), dims)),
            }
        }
        let views = bytes
            .iter()
            .map(|(n, dt, b, d)| {
                TensorView::new(*dt, d.clone(), b)
                    .map(|v| (n.clone(), v))
                    .map_err(|e| Error::Format {
                        path: self.path.clone(),
                        reason: format!("tensor `{n}`: {e}"),
                    })
            })
            .collect::<Result<Vec<_>>>()?;
        let meta: HashMap<String, String> = self.meta.clone().into_iter().collect();
        safetensors::serialize(views, Some(meta)).map_err(|e| Error::Format {
            path: self.path.clone(),
            reason: e.to_string(),
        })
    }

    /// Parse safetensors bytes (tensors F32, F16, BF16, or I8 with their `.qscale`, all read as f32);
    /// `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let fmt = |reason: String| Error::Format {
            path: path.into(),
            reason,
        };
        let st = SafeTensors::deserialize(bytes).map_err(|e| fmt(e.to_string()))?;
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| fmt(e.to_string()))?;
        let f32s = |b: &[u8]| -> Vec<f32> {
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        };
        let mut tensors = BTreeMap::new();
        let mut storage = Storage::F32;
        for (name, view) in st.iter() {
            if view.shape().len() > 4 {
                return Err(fmt(format!(
                    "tensor `{name}` has rank {} > 4",
                    view.shape().len()
                )));
            }
            let b = view.data();
            let data: Vec<f32> = match view.dtype() {
                Dtype::F32 => f32s(b),
                Dtype::F16 => {
                    storage = Storage::F16;
                    b.chunks_exact(2)
                        .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                        .collect()
                }
                Dtype::BF16 => {
                    storage = Storage::BF16;
                    b.chunks_exact(2)
                        .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
                        .collect()
                }
                Dtype::I8 => {
                    storage = Storage::I8Rows;
                    let key = format!("{name}{QSCALE_SUFFIX}");
                    let sv = st
                        .tensor(&key)
                        .map_err(|_| fmt(format!("int8 tensor `{name}` has no `{key}`")))?;
                    let cols = view.shape().last().copied().unwrap_or(1).max(1);
                    let scales = f32s(sv.data());
                    if sv.dtype() != Dtype::F32 || scales.len() * cols != b.len() {
                        return Err(fmt(format!(
                            "`{key}`: {:?} [{}] is not one f32 scale per row of `{name}` {:?}",
                            sv.dtype(),
                            scales.len(),
                            view.shape()
                        )));
                    }
                    b.chunks_exact(cols)
                        .zip(&scales)
                        .flat_map(|(row, &s)| row.iter().map(move |&q| q as i8 as f32 * s))
                        .collect()
                }
                other => {
                    return Err(Error::DtypeMismatch {
                        path: path.into(),
                        name: name.into(),
                        found: format!("{other:?}"),
                    });
                }
            };
            tensors.insert(name.to_string(), Tensor::from_vec(data, view.shape()));
        }
        // The scales were folded into their int8 tensors.
        let folded: Vec<String> = tensors
            .keys()
            .filter_map(|k| k.strip_suffix(QSCALE_SUFFIX))
            .filter(|base| matches!(st.tensor(base).map(|v| v.dtype()), Ok(Dtype::I8)))
            .map(|base| format!("{base}{QSCALE_SUFFIX}"))
            .collect();
        for k in folded {
            tensors.remove(&k);
        }
        let meta = header
            .metadata()
            .clone()
            .unwrap_or_default()
            .into_iter()
            .collect();
        Ok(Self {
            tensors,
            meta,
            path: path.into(),
            storage,
        })
    }

    /// Write atomically: to `{path}.tmp` in the same directory, flushed, then renamed over `path`.
    pub fn save(&mut self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        self.path = path.into();
        let bytes = self.to_bytes()?;
        write_atomic(path, &bytes)
    }

    /// Read a checkpoint; truncated or garbage files are an [`Error::Format`] naming the file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }
}

/// Write `bytes` to `path` through a temporary file and a rename, so that a crash never leaves a
/// half-written file under `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| Error::Io { path: p, source }
    };
    let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Save the parameters of `store` (no prefix) to `path`, atomically.
pub fn save_params(path: impl AsRef<Path>, store: &ParamStore) -> Result<()> {
    let mut c = Checkpoint::new();
    c.insert_params("", store);
    c.save(path)
}

/// Load the parameters of `store` from `path` (names and shapes checked; see
/// [`Checkpoint::load_params`]).
pub fn load_params(path: impl AsRef<Path>, store: &mut ParamStore) -> Result<()> {
    Checkpoint::load(path)?.load_params("", store)
}
