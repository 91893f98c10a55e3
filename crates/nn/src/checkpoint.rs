//! safetensors checkpoints: named f32 tensors plus string metadata, written atomically.
//!
//! Files are plain safetensors, so `safetensors.torch.load_file(path)` returns the same names and
//! values in Python (parameter names follow PyTorch's `state_dict` keys; see [`crate::layers`]).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};

use crate::params::ParamStore;
use crate::{Error, Result, Tensor};

/// A set of named tensors and metadata, as stored in one safetensors file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    tensors: BTreeMap<String, Tensor>,
    meta: BTreeMap<String, String>,
    path: PathBuf,
}

impl Checkpoint {
    /// An empty checkpoint.
    pub fn new() -> Self {
        Self::default()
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

    /// Serialize to safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = self
            .tensors
            .iter()
            .map(|(n, t)| {
                (
                    n.clone(),
                    t.data().iter().flat_map(|x| x.to_le_bytes()).collect(),
                    t.dims().to_vec(),
                )
            })
            .collect();
        let views = bytes
            .iter()
            .map(|(n, b, d)| {
                TensorView::new(Dtype::F32, d.clone(), b)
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

    /// Parse safetensors bytes (every tensor must be F32); `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let fmt = |reason: String| Error::Format {
            path: path.into(),
            reason,
        };
        let st = SafeTensors::deserialize(bytes).map_err(|e| fmt(e.to_string()))?;
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| fmt(e.to_string()))?;
        let mut tensors = BTreeMap::new();
        for (name, view) in st.iter() {
            if view.dtype() != Dtype::F32 {
                return Err(Error::DtypeMismatch {
                    path: path.into(),
                    name: name.into(),
                    found: format!("{:?}", view.dtype()),
                });
            }
            if view.shape().len() > 4 {
                return Err(fmt(format!(
                    "tensor `{name}` has rank {} > 4",
                    view.shape().len()
                )));
            }
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            tensors.insert(name.to_string(), Tensor::from_vec(data, view.shape()));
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
