//! Marching cubes over the sparse volume on the CPU, the shipped mesher (the GPU volume is read
//! back into a [`HostVolume`] and meshed here): an indexed mesh with shared vertices.
//!
//! The cell at voxel `g` has corners `g + CORNERS[i]` (see [`crate::fusion::mc_tables`]). A cell makes
//! faces only if its 8 corners are *valid*: allocated, weight `> 0` and `>= min_weight`. Each
//! voxel owns the edges from itself along +x, +y, +z; the edge from `a` to `b = a + e_axis`
//! carries a vertex when both ends are valid, their signs differ (`F < 0` is inside, `F == 0`
//! outside) and at least one of the 4 cells around it is valid. The vertex is at
//! `t = F_a / (F_a - F_b)`, position `(a + t e_axis) * v` (each axis `(a as f32 + t) * v`),
//! normal `normalize((1 - t) grad(a) + t grad(b))` where `grad` is the central difference of
//! the tsdf over valid neighbours (`(F(+1) - F(-1)) / 2`, one-sided `F(+1) - F(0)` or
//! `F(0) - F(-1)` where one is missing, 0 where both are), and colour `(1 - t) c_a + t c_b`.
//! Triangles point (right-hand rule) to positive tsdf, consistently with the normals.
//!
//! Two passes over the blocks in sorted order (lexicographic on `[x, y, z]`). Pass 1 reads
//! each block with a one-voxel border on the low side and two on the high side (its 26
//! neighbours looked up once), makes the vertices of the edges it owns (numbered in block
//! order, then by local edge id `3 * (l.x + 8 (l.y + 8 l.z)) + axis`) and notes its cells
//! with faces. Pass 2 emits those cells' triangles, finding each edge's vertex by rank in a
//! per-block bit mask of the owned edges that carry one. The result does not depend on the
//! hash map's order.

use crate::fusion::mc_tables::{case_index, tri_table, CORNERS, EDGE_OWNER};
use crate::fusion::tsdf::{BlockMap, HostVolume, BLOCK, BLOCK_VOXELS};
use crate::io::Mesh;

/// Marching-cubes options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshParams {
    /// Voxels with a weight under this (or 0) are not meshed.
    pub min_weight: f32,
}

impl Default for MeshParams {
    fn default() -> Self {
        MeshParams { min_weight: 0.0 }
    }
}

/// Side of the gathered neighbourhood: local coordinates -1 ..= 9.
const N: i32 = BLOCK + 3;
const N3: usize = (N * N * N) as usize;
/// Cells whose lower corner is -1 ..= 7.
const C: i32 = BLOCK + 1;
const EDGE_WORDS: usize = BLOCK_VOXELS * 3 / 64;

#[inline]
fn nidx(l: [i32; 3]) -> usize {
    ((l[0] + 1) + N * ((l[1] + 1) + N * (l[2] + 1))) as usize
}

#[inline]
fn cidx(l: [i32; 3]) -> usize {
    ((l[0] + 1) + C * ((l[1] + 1) + C * (l[2] + 1))) as usize
}

#[inline]
fn edge_id(l: [i32; 3], axis: usize) -> usize {
    3 * (l[0] + BLOCK * (l[1] + BLOCK * l[2])) as usize + axis
}

/// A block's owned edges that carry a vertex, and the index of its first vertex.
struct EdgeRanks {
    mask: [u64; EDGE_WORDS],
    /// Vertex index of the first set bit of each word.
    start: [u32; EDGE_WORDS],
}

impl EdgeRanks {
    #[inline]
    fn index(&self, id: usize) -> u32 {
        let (w, b) = (id / 64, id % 64);
        debug_assert!(self.mask[w] >> b & 1 == 1, "edge {id} has no vertex");
        self.start[w] + (self.mask[w] & ((1u64 << b) - 1)).count_ones()
    }
}

/// A block with a one-voxel border below and two above: tsdf, validity, colour.
struct Neighbourhood {
    f: Vec<f32>,
    ok: Vec<bool>,
    color: Vec<[f32; 3]>,
    cell_ok: Vec<bool>,
}

impl Neighbourhood {
    fn new() -> Self {
        Neighbourhood {
            f: vec![0.0; N3],
            ok: vec![false; N3],
            color: vec![[0.0; 3]; N3],
            cell_ok: vec![false; (C * C * C) as usize],
        }
    }

    fn gather(&mut self, volume: &HostVolume, k: [i32; 3], min_weight: f32) {
        self.ok.fill(false);
        // per axis, the neighbour offset and the local range of it that falls in -1 ..= 9
        let span = |d: i32| match d {
            -1 => (BLOCK - 1)..BLOCK,
            0 => 0..BLOCK,
            _ => 0..2,
        };
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let Some(b) = volume.block([k[0] + dx, k[1] + dy, k[2] + dz]) else { continue };
                    for z in span(dz) {
                        for y in span(dy) {
                            for x in span(dx) {
                                let vox = &b.voxels[(x + BLOCK * (y + BLOCK * z)) as usize];
                                let i = nidx([x + BLOCK * dx, y + BLOCK * dy, z + BLOCK * dz]);
                                self.f[i] = vox.tsdf;
                                self.ok[i] = vox.weight > 0.0 && vox.weight >= min_weight;
                                self.color[i] = vox.color;
                            }
                        }
                    }
                }
            }
        }
        for z in -1..BLOCK {
            for y in -1..BLOCK {
                for x in -1..BLOCK {
                    self.cell_ok[cidx([x, y, z])] =
                        CORNERS.iter().all(|c| self.ok[nidx([x + c[0], y + c[1], z + c[2]])]);
                }
            }
        }
    }

    /// The tsdf gradient (per voxel) at local voxel `l` over valid neighbours.
    fn gradient(&self, l: [i32; 3]) -> [f32; 3] {
        let mut g = [0.0f32; 3];
        let f0 = self.f[nidx(l)];
        for (a, ga) in g.iter_mut().enumerate() {
            let (mut hi, mut lo) = (l, l);
            hi[a] += 1;
            lo[a] -= 1;
            let (ih, il) = (nidx(hi), nidx(lo));
            *ga = match (self.ok[ih], self.ok[il]) {
                (true, true) => (self.f[ih] - self.f[il]) * 0.5,
                (true, false) => self.f[ih] - f0,
                (false, true) => f0 - self.f[il],
                (false, false) => 0.0,
            };
        }
        g
    }
}

/// Extracts the zero level set of the volume as an indexed mesh (see the module docs).
pub fn marching_cubes(volume: &HostVolume, params: &MeshParams) -> Mesh {
    let v = volume.voxel_size();
    let table = tri_table();
    let keys = volume.block_coords();
    let mut mesh = Mesh::default();
    let mut ranks: BlockMap<EdgeRanks> = BlockMap::default();
    // per block (in `keys` order), its cells with faces: (local linear index, case)
    let mut cells: Vec<Vec<(u16, u8)>> = Vec::with_capacity(keys.len());
    let mut nb = Neighbourhood::new();
    let to8 = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u8;

    // pass 1: vertices of the owned edges, cells with faces
    for &k in &keys {
        nb.gather(volume, k, params.min_weight);
        let mut mask = [0u64; EDGE_WORDS];
        let first = mesh.positions.len() as u32;
        let mut block_cells = Vec::new();
        for z in 0..BLOCK {
            for y in 0..BLOCK {
                for x in 0..BLOCK {
                    let l = [x, y, z];
                    let ia = nidx(l);
                    if nb.cell_ok[cidx(l)] {
                        let f = CORNERS.map(|c| nb.f[nidx([x + c[0], y + c[1], z + c[2]])]);
                        let case = case_index(&f);
                        if case != 0 && case != 255 {
                            block_cells.push(((x + BLOCK * (y + BLOCK * z)) as u16, case as u8));
                        }
                    }
                    if !nb.ok[ia] {
                        continue;
                    }
                    for axis in 0..3 {
                        let mut lb = l;
                        lb[axis] += 1;
                        let ib = nidx(lb);
                        let (fa, fb) = (nb.f[ia], nb.f[ib]);
                        if !nb.ok[ib] || (fa < 0.0) == (fb < 0.0) {
                            continue;
                        }
                        // the 4 cells around the edge: l minus {0,1} on the two other axes
                        let (p, q) = ((axis + 1) % 3, (axis + 2) % 3);
                        let used = (0..4).any(|s| {
                            let mut c = l;
                            c[p] -= s & 1;
                            c[q] -= s >> 1;
                            nb.cell_ok[cidx(c)]
                        });
                        if !used {
                            continue;
                        }
                        let t = fa / (fa - fb);
                        let g = [BLOCK * k[0] + x, BLOCK * k[1] + y, BLOCK * k[2] + z];
                        let mut pos = [0.0f32; 3];
                        for a in 0..3 {
                            let off = if a == axis { t } else { 0.0 };
                            pos[a] = (g[a] as f32 + off) * v;
                        }
                        let (ga, gb) = (nb.gradient(l), nb.gradient(lb));
                        let n = [0, 1, 2].map(|a| (1.0 - t) * ga[a] + t * gb[a]);
                        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                        let normal = if len > 0.0 && len.is_finite() {
                            n.map(|x| x / len)
                        } else {
                            let mut e = [0.0; 3];
                            e[axis] = if fb > fa { 1.0 } else { -1.0 };
                            e
                        };
                        let (ca, cb) = (nb.color[ia], nb.color[ib]);
                        mesh.positions.push(pos);
                        mesh.normals.push(normal);
                        mesh.colors.push([0, 1, 2].map(|c| to8((1.0 - t) * ca[c] + t * cb[c])));
                        let id = edge_id(l, axis);
                        mask[id / 64] |= 1 << (id % 64);
                    }
                }
            }
        }
        if mesh.positions.len() as u32 > first {
            let mut start = [0u32; EDGE_WORDS];
            let mut acc = first;
            for (s, m) in start.iter_mut().zip(&mask) {
                *s = acc;
                acc += m.count_ones();
            }
            ranks.insert(k, EdgeRanks { mask, start });
        }
        cells.push(block_cells);
    }

    // pass 2: triangles
    for (&k, block_cells) in keys.iter().zip(&cells) {
        if block_cells.is_empty() {
            continue;
        }
        // the blocks owning the edges of this block's cells: k + {0,1}^3, index x + 2y + 4z
        let owners: [Option<&EdgeRanks>; 8] =
            std::array::from_fn(|i| ranks.get(&[k[0] + (i & 1) as i32, k[1] + (i >> 1 & 1) as i32, k[2] + (i >> 2) as i32]));
        for &(cell, case) in block_cells {
            let c = cell as i32;
            let l = [c % BLOCK, (c / BLOCK) % BLOCK, c / (BLOCK * BLOCK)];
            let row = &table[case as usize];
            for tri in row.chunks_exact(3).take_while(|t| t[0] >= 0) {
                let idx = [0, 1, 2].map(|j| {
                    let (off, axis) = EDGE_OWNER[tri[j] as usize];
                    let o = [l[0] + off[0], l[1] + off[1], l[2] + off[2]];
                    let which = (o[0] >= BLOCK) as usize | ((o[1] >= BLOCK) as usize) << 1 | ((o[2] >= BLOCK) as usize) << 2;
                    let local = o.map(|x| x % BLOCK);
                    owners[which].expect("the owner block of a used edge has vertices").index(edge_id(local, axis))
                });
                mesh.triangles.push(idx);
            }
        }
    }
    mesh
}
