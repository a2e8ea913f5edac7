// Winograd minimal filtering F(m, 3) along one axis (Lavin & Gray 2016, "Fast Algorithms for
// Convolutional Neural Networks"), shared by the build script (which renders the input and
// output transforms into `shaders/winograd.wgsl.in`) and `ops::conv::variant` (which transforms the
// weights and dispatches the kernels). One definition of the matrices for both.
//
// For a 3-tap correlation y_i = sum_k g_k d_(i + k), i < m, over alpha = m + 2 inputs:
// y = AT [(G g) * (BT d)], elementwise product in the middle. Along an axis the kernel does
// not span (the depth of a 2D convolution) the transform is the identity: m = 1, alpha = 1.
//
// The matrices come from the Toom-Cook construction at m + 1 finite interpolation points and
// infinity: AT[i][j] = p_j^i; G[j][k] = p_j^k / prod_(l != j) (p_j - p_l); BT[j] = the
// coefficients of prod_(l != j) (x - p_l); the point at infinity adds AT's last column
// (0, ..., 0, 1), G's last row (0, 0, 1) and BT's last row prod_l (x - p_l).

/// Input transform BT (alpha x alpha), weight transform G (alpha x 3) and output transform AT
/// (m x alpha) of F(m, 3).
pub struct Axis {
    pub m: u32,
    pub bt: Vec<Vec<f64>>,
    pub g: Vec<[f64; 3]>,
    pub at: Vec<Vec<f64>>,
}

impl Axis {
    pub fn alpha(&self) -> u32 {
        self.bt.len() as u32
    }
}

/// Coefficients (lowest power first) of prod (x - r) over `roots`.
fn poly(roots: &[f64]) -> Vec<f64> {
    let mut c = vec![1.0];
    for &r in roots {
        let mut next = vec![0.0; c.len() + 1];
        for (i, &v) in c.iter().enumerate() {
            next[i + 1] += v;
            next[i] -= r * v;
        }
        c = next;
    }
    c
}

/// F(m, 3) at the m + 1 finite `points` and infinity.
pub fn toom_cook(m: usize, points: &[f64]) -> Axis {
    assert_eq!(points.len(), m + 1, "F({m}, 3) needs {} finite points", m + 1);
    let alpha = m + 2;
    let mut bt = Vec::with_capacity(alpha);
    let mut g = Vec::with_capacity(alpha);
    for (j, &p) in points.iter().enumerate() {
        let others: Vec<f64> = points.iter().enumerate().filter(|&(l, _)| l != j).map(|(_, &q)| q).collect();
        let mut row = poly(&others);
        row.resize(alpha, 0.0);
        bt.push(row);
        let f: f64 = others.iter().map(|q| p - q).product();
        g.push([1.0 / f, p / f, p * p / f]);
    }
    bt.push(poly(points));
    g.push([0.0, 0.0, 1.0]);
    let at = (0..m)
        .map(|i| {
            let mut row: Vec<f64> = points.iter().map(|p| p.powi(i as i32)).collect();
            row.push(if i + 1 == m { 1.0 } else { 0.0 });
            row
        })
        .collect();
    Axis { m: m as u32, bt, g, at }
}

/// The transform of `m` outputs a tile along one axis: no transform (an axis of kernel size 1),
/// F(2, 3) at points 0, 1, -1, or F(4, 3) at 0, 3/4, -3/4, 3/2, -3/2. The F(4, 3) points were
/// searched for the smallest float32 error of a 2D layer (64 channels, ReLU inputs) among
/// symmetric dyadic pairs (benches/winograd_points.py): it is half that of the points 0, 1,
/// -1, 1/2, -1/2 that Barabasz et al. 2020 recommend ("Error analysis and improving the
/// accuracy of Winograd convolution for deep neural networks") and of Lavin & Gray's 0, 1, -1,
/// 2, -2 (docs/performance.md).
pub fn axis(m: u32) -> Axis {
    match m {
        1 => Axis { m: 1, bt: vec![vec![1.0]], g: vec![[1.0, 0.0, 0.0]], at: vec![vec![1.0]] },
        2 => toom_cook(2, &[0.0, 1.0, -1.0]),
        4 => toom_cook(4, &[0.0, 0.75, -0.75, 1.5, -1.5]),
        _ => panic!("no F({m}, 3)"),
    }
}

/// The transforms rendered into the shader: the input and output transforms' entry points and
/// the outputs per tile along (D, H, W).
pub const VARIANTS: &[(&str, &str, [u32; 3])] = &[
    ("in_f2_3d", "out_f2_3d", [2, 2, 2]),
    ("in_f2_2d", "out_f2_2d", [1, 2, 2]),
    ("in_f4_2d", "out_f4_2d", [1, 4, 4]),
    ("in_f4_3d", "out_f4_3d", [4, 4, 4]),
    ("in_f244_3d", "out_f244_3d", [2, 4, 4]),
];

/// Tile positions of one slab block: a block is VW x VH positions of the transformed tensors.
pub const VW: u32 = 64;
pub const VH: u32 = 8;
