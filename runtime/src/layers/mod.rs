//! Network building blocks over `kernels`: the point cloud transformer (`pct`) and its
//! geometry (`point_geometry`: FPS, kNN, the spatial order), the transformer encoder/decoder
//! (`transformer`), the centroid MLP (`mlp`) and the token embeddings (`embeddings`). Each keeps its weights' use, forward pass and scratch size.

pub mod embeddings;
pub mod mlp;
pub mod pct;
mod point_geometry;
pub mod transformer;
