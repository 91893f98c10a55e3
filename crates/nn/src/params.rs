//! Named parameters and their gradients.
//!
//! Names are hierarchical, dot-separated, and map one-to-one to safetensors keys and to the keys of a
//! PyTorch `state_dict` (`actor.0.weight`, `encoder.gru.weight_ih`).

use std::collections::HashMap;

use crate::{Error, Result, Tensor};

/// Handle of one parameter in a [`ParamStore`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ParamId(pub(crate) u32);

impl ParamId {
    /// Position of the parameter in its store (the order it was added in).
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// Join a prefix and a name with a dot (`join("actor", "0") == "actor.0"`); an empty prefix is skipped.
pub fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}

/// The parameters of one or more models, in insertion order, with unique names.
#[derive(Clone, Debug, Default)]
pub struct ParamStore {
    names: Vec<String>,
    values: Vec<Tensor>,
    index: HashMap<String, ParamId>,
}

impl ParamStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Add a parameter.
    ///
    /// # Panics
    /// If `name` is already taken (two layers built with the same prefix).
    #[track_caller]
    pub fn add(&mut self, name: impl Into<String>, value: Tensor) -> ParamId {
        let name = name.into();
        assert!(
            !self.index.contains_key(&name),
            "ParamStore::add: duplicate parameter name `{name}`"
        );
        let id = ParamId(self.values.len() as u32);
        self.index.insert(name.clone(), id);
        self.names.push(name);
        self.values.push(value);
        id
    }

    /// Number of parameters (tensors).
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// True when the store holds no parameter.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Total number of scalars over all parameters.
    pub fn num_scalars(&self) -> usize {
        self.values.iter().map(Tensor::numel).sum()
    }

    /// The value of a parameter.
    pub fn get(&self, id: ParamId) -> &Tensor {
        &self.values[id.index()]
    }

    /// The value of a parameter, mutable.
    pub fn get_mut(&mut self, id: ParamId) -> &mut Tensor {
        &mut self.values[id.index()]
    }

    /// The name of a parameter.
    pub fn name(&self, id: ParamId) -> &str {
        &self.names[id.index()]
    }

    /// Look a parameter up by name.
    pub fn id(&self, name: &str) -> Option<ParamId> {
        self.index.get(name).copied()
    }

    /// Every parameter id, in insertion order.
    pub fn ids(&self) -> impl Iterator<Item = ParamId> + use<> {
        (0..self.values.len() as u32).map(ParamId)
    }

    /// `(id, name, value)` for every parameter, in insertion order.
    pub fn iter(&self) -> impl Iterator<Item = (ParamId, &str, &Tensor)> {
        self.names
            .iter()
            .zip(&self.values)
            .enumerate()
            .map(|(i, (n, v))| (ParamId(i as u32), n.as_str(), v))
    }

    /// Ids of the parameters whose names start with `prefix` (e.g. to freeze a sub-network).
    pub fn ids_with_prefix(&self, prefix: &str) -> Vec<ParamId> {
        self.iter()
            .filter(|(_, n, _)| n.starts_with(prefix))
            .map(|(id, _, _)| id)
            .collect()
    }

    /// Copy all values from `other`, which must hold the same names and shapes.
    ///
    /// # Panics
    /// If the stores differ in names or shapes.
    #[track_caller]
    pub fn copy_from(&mut self, other: &ParamStore) {
        assert_eq!(
            self.names, other.names,
            "ParamStore::copy_from: parameter names differ"
        );
        for (dst, src) in self.values.iter_mut().zip(&other.values) {
            assert_eq!(
                dst.shape(),
                src.shape(),
                "ParamStore::copy_from: shapes differ"
            );
            dst.data_mut().copy_from_slice(src.data());
        }
    }
}

/// One gradient buffer per parameter of a [`ParamStore`], same order and shapes.
#[derive(Clone, Debug, Default)]
pub struct Grads {
    bufs: Vec<Tensor>,
}

impl Grads {
    /// Zero gradients shaped like `store`.
    pub fn zeros_like(store: &ParamStore) -> Self {
        Self {
            bufs: store
                .values
                .iter()
                .map(|v| Tensor::zeros(v.shape()))
                .collect(),
        }
    }

    /// Make the buffers match `store` (after parameters were added) and zero them.
    pub fn reset(&mut self, store: &ParamStore) {
        if self.bufs.len() != store.len()
            || self
                .bufs
                .iter()
                .zip(&store.values)
                .any(|(g, v)| g.shape() != v.shape())
        {
            *self = Self::zeros_like(store);
        } else {
            self.zero();
        }
    }

    /// Set every gradient to zero.
    pub fn zero(&mut self) {
        for b in &mut self.bufs {
            b.data_mut().fill(0.0);
        }
    }

    /// Number of buffers.
    pub fn len(&self) -> usize {
        self.bufs.len()
    }

    /// True when there are no buffers.
    pub fn is_empty(&self) -> bool {
        self.bufs.is_empty()
    }

    /// The gradient of one parameter.
    pub fn get(&self, id: ParamId) -> &Tensor {
        &self.bufs[id.index()]
    }

    /// The gradient of one parameter, mutable.
    pub fn get_mut(&mut self, id: ParamId) -> &mut Tensor {
        &mut self.bufs[id.index()]
    }

    /// Multiply every gradient by `s`.
    pub fn scale(&mut self, s: f32) {
        for b in &mut self.bufs {
            b.data_mut().iter_mut().for_each(|x| *x *= s);
        }
    }

    /// The L2 norm over all gradients together (accumulated in f64).
    pub fn global_norm(&self) -> f32 {
        let s: f64 = self
            .bufs
            .iter()
            .flat_map(|b| b.data())
            .map(|&x| x as f64 * x as f64)
            .sum();
        s.sqrt() as f32
    }

    /// Scale all gradients so that their global norm is at most `max_norm`, as PyTorch's
    /// `clip_grad_norm_` does (factor `max_norm / (norm + 1e-6)`, never above 1). Returns the norm
    /// before clipping.
    pub fn clip_global_norm(&mut self, max_norm: f32) -> f32 {
        let norm = self.global_norm();
        let coef = max_norm / (norm + 1e-6);
        if coef < 1.0 {
            self.scale(coef);
        }
        norm
    }

    /// Check that every gradient is finite; the error names the first offending parameter.
    pub fn check_finite(&self, store: &ParamStore) -> Result<()> {
        for (i, b) in self.bufs.iter().enumerate() {
            if let Some((index, &value)) = b.data().iter().enumerate().find(|(_, x)| !x.is_finite())
            {
                return Err(Error::NonFinite {
                    name: format!("grad of {}", store.names[i]),
                    index,
                    value,
                });
            }
        }
        Ok(())
    }
}
