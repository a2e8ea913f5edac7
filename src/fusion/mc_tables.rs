//! The marching-cubes case table, built once from the cube's geometry.
//!
//! Corner and edge numbering are Lorensen & Cline's as tabulated by Paul Bourke
//! ("Polygonising a scalar field", 1994): corner `i` of the cell at `g` is `g + CORNERS[i]`,
//! edge `e` joins corners `EDGES[e]`, and the case index has bit `i` set when corner `i` is
//! inside (`F < 0`; `F == 0` counts as outside). The triangles of a case are derived here
//! rather than copied: on each cube face, every maximal run of consecutive inside corners is
//! cut off by one segment from the edge entering the run to the edge leaving it (faces walked
//! counter-clockwise seen from outside the cube). On an ambiguous face (inside corners
//! diagonal) the inside corners are therefore separated, which is the face rule of Bourke's
//! table, and since the rule depends on the face's four signs only, two cells sharing a face
//! cut it alike: the mesh is crack-free. The segments chain into closed loops (the same loops
//! as Bourke's table), each loop is triangulated without a diagonal lying in a cube face (such
//! a diagonal could be shared with the neighbouring cell, an edge of four triangles), and the
//! orientation makes every triangle's normal (right-hand rule) point to `F >= 0`. A case has
//! at most 5 triangles, as in Bourke's table.

use std::sync::OnceLock;

/// Corner offsets.
pub const CORNERS: [[i32; 3]; 8] = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]];

/// The two corners of each edge.
pub const EDGES: [[usize; 2]; 12] =
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]];

/// The cube's faces, corners counter-clockwise seen from outside.
const FACES: [[usize; 4]; 6] = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [3, 7, 6, 2], [0, 4, 7, 3], [1, 2, 6, 5]];

/// Per case, up to 5 triangles as edge numbers, terminated by -1 (the layout of Bourke's
/// `triTable`, ready to upload to a GPU).
pub type TriTable = [[i8; 16]; 256];

/// The owner of each edge: the corner offset of its lower end and its axis (0 x, 1 y, 2 z).
/// Each voxel owns the edges from itself along +x, +y and +z.
pub const EDGE_OWNER: [([i32; 3], usize); 12] = {
    let mut out = [([0i32; 3], 0usize); 12];
    let mut e = 0;
    while e < 12 {
        let (a, b) = (CORNERS[EDGES[e][0]], CORNERS[EDGES[e][1]]);
        let mut axis = 0;
        while a[axis] == b[axis] {
            axis += 1;
        }
        out[e] = (if a[axis] < b[axis] { a } else { b }, axis);
        e += 1;
    }
    out
};

fn edge_between(a: usize, b: usize) -> usize {
    EDGES.iter().position(|e| (e[0] == a && e[1] == b) || (e[0] == b && e[1] == a)).expect("adjacent corners")
}

/// Whether two edges lie on a common face of the cube.
fn share_face(a: usize, b: usize) -> bool {
    FACES.iter().any(|f| {
        let on = |e: usize| (0..4).any(|i| edge_between(f[i], f[(i + 1) % 4]) == e);
        on(a) && on(b)
    })
}

/// Triangulates a loop of edge vertices (in loop order, keeping its orientation) without a
/// diagonal between two vertices on a common cube face: such a diagonal would lie in the face,
/// where the neighbouring cell could use the same segment (an edge of four triangles). The
/// first triangulation found, trying apexes in order for the side `(ring[0], ring[last])`.
fn triangulate(ring: &[usize]) -> Option<Vec<[usize; 3]>> {
    let n = ring.len();
    if n < 3 {
        return Some(Vec::new());
    }
    if n == 3 {
        return Some(vec![[ring[0], ring[1], ring[2]]]);
    }
    for k in 1..n - 1 {
        if (k != 1 && share_face(ring[0], ring[k])) || (k != n - 2 && share_face(ring[k], ring[n - 1])) {
            continue;
        }
        let (Some(left), Some(right)) = (triangulate(&ring[..=k]), triangulate(&ring[k..])) else { continue };
        let mut out = vec![[ring[0], ring[k], ring[n - 1]]];
        out.extend(left);
        out.extend(right);
        return Some(out);
    }
    None
}

fn build() -> TriTable {
    let mut table = [[-1i8; 16]; 256];
    for (case, row) in table.iter_mut().enumerate() {
        let inside = |c: usize| case >> c & 1 == 1;
        // next[e]: the edge the loop goes to from edge e
        let mut next = [usize::MAX; 12];
        for face in FACES {
            for i in 0..4 {
                let (prev, cur) = (face[(i + 3) % 4], face[i]);
                if inside(prev) || !inside(cur) {
                    continue;
                }
                // a run of inside corners starts at `cur`
                let mut j = i;
                while inside(face[(j + 1) % 4]) {
                    j = (j + 1) % 4;
                }
                let e_in = edge_between(prev, cur);
                let e_out = edge_between(face[j], face[(j + 1) % 4]);
                debug_assert_eq!(next[e_in], usize::MAX);
                next[e_in] = e_out;
            }
        }
        let mut used = [false; 12];
        let mut n = 0;
        for start in 0..12 {
            if next[start] == usize::MAX || used[start] {
                continue;
            }
            let mut ring = vec![start];
            used[start] = true;
            let mut e = next[start];
            while e != start {
                assert!(!used[e], "case {case}: loops cross");
                used[e] = true;
                ring.push(e);
                e = next[e];
            }
            let tris = triangulate(&ring).unwrap_or_else(|| panic!("case {case}: loop {ring:?} has no triangulation"));
            for t in tris {
                assert!(n + 3 < 16, "case {case}: more than 5 triangles");
                row[n..n + 3].copy_from_slice(&t.map(|e| e as i8));
                n += 3;
            }
        }
    }
    table
}

/// The triangle table (built at first use).
pub fn tri_table() -> &'static TriTable {
    static TABLE: OnceLock<TriTable> = OnceLock::new();
    TABLE.get_or_init(build)
}

/// The case index of 8 corner values: bit `i` set when `f[i] < 0`.
#[inline]
pub fn case_index(f: &[f32; 8]) -> usize {
    f.iter().enumerate().fold(0, |acc, (i, &v)| acc | (((v < 0.0) as usize) << i))
}
