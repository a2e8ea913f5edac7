//! The self-check's cases: a tiny run of an op on seeded data and the answer its CPU reference
//! gives. Each op declares its own in its file (the `checks` of its [`crate::ops::OpDecl`]);
//! [`crate::selfcheck`] runs them all at start-up.
//!
//! Sizes leave partial workgroups in x and y and outputs start as NaN, so an element a kernel
//! fails to write shows.

use crate::error::Result;
use crate::gpu::kernel::Op;
use crate::gpu::tensor::{Shape, Tensor};
use crate::gpu::Gpu;
use crate::reference;
use crate::spec::ConvWeights;

/// Where a check's kernel writes: something the check reads back.
pub trait CheckOutput {
    /// The values the check compares, in (C, D, H, W) order (a future: in a browser the
    /// readback is awaited, [`crate::gpu::tensor::map_read_async`]).
    fn values<'a>(&'a self, gpu: &'a Gpu) -> Values<'a>;
}

/// What [`CheckOutput::values`] returns.
pub type Values<'a> = std::pin::Pin<Box<dyn std::future::Future<Output = Result<Vec<f32>>> + 'a>>;

impl CheckOutput for Tensor {
    fn values<'a>(&'a self, gpu: &'a Gpu) -> Values<'a> {
        Box::pin(self.read_async(gpu))
    }
}

/// The top-left `h x w` of each channel of a tensor (outputs larger than the image).
pub struct TopLeft {
    pub tensor: Tensor,
    pub h: u32,
    pub w: u32,
}

impl CheckOutput for TopLeft {
    fn values<'a>(&'a self, gpu: &'a Gpu) -> Values<'a> {
        Box::pin(async move { Ok(reference::image::crop(&self.tensor.read_async(gpu).await?, self.tensor.shape, self.h, self.w)) })
    }
}

/// One kernel run and its known answer.
pub struct Check {
    /// What is checked ("conv3d 8->16 k3", ...).
    pub name: &'static str,
    /// The expected output (the CPU reference's answer), in the order its output reads back
    /// ([`CheckOutput`]).
    pub want: Vec<f32>,
    /// Largest allowed |got - want|, relative to max(1, |want|).
    pub tol: f32,
    /// Share of elements allowed past `tol` (0 but for the filters whose answer is a choice
    /// that f32 rounding can flip on a tie); every element must be finite either way.
    pub allowed_off: f32,
    pub(crate) op: Op,
    out: Box<dyn CheckOutput>,
    _inputs: Vec<Tensor>,
}

impl Check {
    /// `op` writing `out`, whose values must be `want` within 1e-4; `inputs` are kept alive
    /// until the check has run.
    pub fn new(name: &'static str, op: Op, out: impl CheckOutput + 'static, want: Vec<f32>, inputs: Vec<Tensor>) -> Check {
        Check { name, want, tol: 1e-4, allowed_off: 0.0, op, out: Box::new(out), _inputs: inputs }
    }

    /// The same check with tolerance `tol` and `allowed_off` of the elements allowed past it.
    pub fn tolerance(mut self, tol: f32, allowed_off: f32) -> Check {
        self.tol = tol;
        self.allowed_off = allowed_off;
        self
    }

    /// The output as the check compares it.
    pub(crate) async fn read(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        self.out.values(gpu).await
    }

    /// The first element of `got` that differs from `want`, if more than `allowed_off` of them
    /// do: (index, got, want, how many differ).
    pub(crate) fn mismatch(&self, got: &[f32]) -> Option<(usize, f32, f32, usize)> {
        if got.len() != self.want.len() {
            return Some((got.len().min(self.want.len()), f32::NAN, f32::NAN, got.len().abs_diff(self.want.len())));
        }
        let bad = |g: f32, w: f32| !g.is_finite() || (g - w).abs() > self.tol * w.abs().max(1.0);
        let off: Vec<usize> = (0..got.len()).filter(|&i| bad(got[i], self.want[i])).collect();
        let unwritten = got.iter().any(|g| !g.is_finite());
        let allowed = (self.allowed_off * got.len() as f32) as usize;
        if unwritten || off.len() > allowed {
            let i = got.iter().position(|g| !g.is_finite()).unwrap_or(off[0]);
            return Some((i, got[i], self.want[i], off.len()));
        }
        None
    }
}

/// `n` values in [-1, 1) from `seed` (splitmix64), so the checks need no random crate and
/// are the same on every run.
pub fn seeded(seed: u64, n: usize) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x5851_f42d_4c95_7f2d;
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            ((z >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// A tensor holding `data`.
pub fn upload(gpu: &Gpu, s: Shape, data: &[f32], label: &str) -> Result<Tensor> {
    Tensor::from_data(gpu, s, data, label)
}

/// A tensor filled with NaN, so what a kernel leaves unwritten shows.
pub fn poisoned(gpu: &Gpu, s: Shape, label: &str) -> Result<Tensor> {
    let t = Tensor::new(gpu, s, label)?;
    t.poison(gpu);
    Ok(t)
}

/// Seeded convolution weights (`cout x cin x k`, He-like scale) with a seeded bias.
pub fn conv_weights(seed: u64, cin: u32, cout: u32, k: [u32; 3]) -> ConvWeights {
    let taps = k.iter().product::<u32>();
    let scale = 1.0 / ((cin * taps) as f32).sqrt();
    ConvWeights {
        cout,
        cin,
        k,
        weight: seeded(seed, (cout * cin * taps) as usize).into_iter().map(|v| v * scale).collect(),
        bias: Some(seeded(seed + 1, cout as usize)),
    }
}

/// The post-processing filters' scene: two colours whose disparity steps where the colour does,
/// with texture so block matching has something to match, an `w x h` image padded to
/// `wp x hp` as the network's outputs are.
pub struct FilterScene {
    pub h: u32,
    pub w: u32,
    pub hp: u32,
    pub wp: u32,
    /// The left and right images (RGB in [0, 1], row-major) and the disparity (px).
    pub rgb: Vec<f32>,
    pub rgb_right: Vec<f32>,
    pub disp: Vec<f32>,
    /// Both images normalised as the network's inputs and padded, and the padded disparity.
    pub guide: Tensor,
    pub right: Tensor,
    pub padded_disp: Tensor,
}

impl FilterScene {
    pub fn new(gpu: &Gpu) -> Result<FilterScene> {
        use crate::spec::image::{IMAGENET_MEAN, IMAGENET_STD};
        let (h, w, hp, wp) = (9u32, 13u32, 16u32, 16u32);
        let noise = seeded(19, (4 * h * w) as usize);
        let mut rgb = Vec::new();
        let mut rgb_right = Vec::new();
        let mut disp = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let fg = x >= 6;
                let base = if fg { [0.8, 0.3, 0.2] } else { [0.2, 0.5, 0.7] };
                let t = 0.15 * ((x as f32 * 1.3).sin() + (y as f32 * 0.7).cos());
                for k in 0..3 {
                    rgb.push((base[k] + t + 0.02 * noise[4 * i + k]).clamp(0.0, 1.0));
                    let xs = (x as f32 + 2.0).min(w as f32 - 1.0);
                    rgb_right.push((base[k] + 0.15 * ((xs * 1.3).sin() + (y as f32 * 0.7).cos())).clamp(0.0, 1.0));
                }
                disp.push(if x >= 7 { 6.0 } else { 2.0 } + 0.5 * noise[4 * i + 3]);
            }
        }
        let guide = reference::image::normalize_pad(&rgb, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
        let right = reference::image::normalize_pad(&rgb_right, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
        let mut dpad = vec![1000.0f32; (hp * wp) as usize];
        for y in 0..h {
            for x in 0..w {
                dpad[(y * wp + x) as usize] = disp[(y * w + x) as usize];
            }
        }
        Ok(FilterScene {
            h,
            w,
            hp,
            wp,
            guide: upload(gpu, Shape::map(3, hp, wp), &guide, "guide")?,
            right: upload(gpu, Shape::map(3, hp, wp), &right, "right")?,
            padded_disp: upload(gpu, Shape::map(1, hp, wp), &dpad, "disp")?,
            rgb,
            rgb_right,
            disp,
        })
    }

    /// Its tensors, for a check to keep alive.
    pub fn into_inputs(self) -> Vec<Tensor> {
        vec![self.guide, self.right, self.padded_disp]
    }
}
