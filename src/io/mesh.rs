//! An indexed triangle mesh with per-vertex normals and colours.

/// Vertices are shared between the triangles that use them. Triangles wind counter-clockwise
/// seen from the side their normals point to (outside, towards free space).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    /// Unit normals, one per vertex (empty when unknown).
    pub normals: Vec<[f32; 3]>,
    /// Colours, one per vertex (empty when unknown).
    pub colors: Vec<[u8; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }
}
