//! wary-nn placeholder
