//! Geometry: voxel-grid subsampling, kd-tree neighbourhoods, normals and the
//! multi-level KPConv pyramid.

pub mod pyramid;
