//! A start-up self-check: tiny runs of every kernel the engine uses, against answers the CPU
//! references compute, so that a driver that computes wrong results is caught before it
//! gives wrong depth.
//!
//! Each check runs the real op (the same shader, variant and pipeline constants the network
//! uses, from the device's pipeline cache) on seeded data at sizes that leave partial
//! workgroups in x and y, on an output first filled with NaN: an element the kernel fails to
//! write shows. On lavapipe the checks cost well under a second once the driver has compiled
//! the shaders (Mesa keeps compiled shaders on disk); the pipelines they build are the ones
//! the network needs anyway, so the first run only moves the compile earlier.
//!
//! ```no_run
//! let gpu = drnet_wgpu::Gpu::from_env()?;
//! let report = gpu.self_check()?; // Err(Error::SelfCheck { .. }) names the adapter and driver
//! println!("{report}");
//! # Ok::<(), drnet_wgpu::Error>(())
//! ```
//!
//! Tests build the checks with [`checks`], change an expected value and run them with
//! [`verify`] to see the mismatch caught.

use std::time::{Duration, Instant};

use crate::gpu::device::{describe, Gpu};
use crate::error::{Error, Result};
use crate::gpu::kernel::{run, Op};
use crate::ops::conv::{conv, ConvSpec, ConvWeights, GpuConvWeights};
use crate::ops::cost_conv::{cost_conv, GpuCostConvWeights};
use crate::ops::cost_volume::cost_volume;
use crate::ops::deconv3d::{deconv3d, DeconvWeights, GpuDeconvWeights};
use crate::gpu::Chans;
use crate::ops::elementwise as ew;
use crate::ops::image::{crop, normalize_pad, CropFrom, CropOutput, ImageUpload, PixelFormat, IMAGENET_MEAN, IMAGENET_STD};
use crate::ops::median::{weighted_median, MedianFilter, BRACKET};
use crate::ops::pool::{avg_pool, global_avg_pool};
use crate::ops::regression::{regression, Regression};
use crate::ops::subpixel::refine;
use crate::ops::warp::warp;
use crate::reference;
use crate::gpu::tensor::{Shape, Tensor};

/// What the self-check's error adds for `backend`: on a machine with no Vulkan driver
/// installed wgpu falls back to its OpenGL backend, and the fix is the driver.
fn backend_hint(backend: wgpu::Backend) -> String {
    if backend == wgpu::Backend::Gl {
        ". This is wgpu's OpenGL backend, which the engine is not built for: install a Vulkan driver (on a \
         machine without a GPU, Mesa's CPU one; Debian/Ubuntu: `apt-get install mesa-vulkan-drivers`, as \
         scripts/setup.sh does)"
            .to_string()
    } else {
        String::new()
    }
}

/// Where a check's kernel writes.
enum Out {
    Tensor(Tensor),
    Crop(CropOutput),
}

/// One kernel run and its known answer.
pub struct Check {
    /// What is checked ("conv3d 8->16 k3", ...).
    pub name: &'static str,
    /// The expected output (the CPU reference's answer), in the output's (C, D, H, W) order,
    /// or its top-left `crop` when set.
    pub want: Vec<f32>,
    /// Largest allowed |got - want|, relative to max(1, |want|).
    pub tol: f32,
    /// Share of elements allowed past `tol` (0 but for the filters whose answer is a choice
    /// that f32 rounding can flip on a tie); every element must be finite either way.
    pub allowed_off: f32,
    /// Compare only the top-left h x w of each channel (outputs larger than the image).
    crop: Option<(u32, u32)>,
    op: Op,
    out: Out,
    _inputs: Vec<Tensor>,
}

/// What [`verify`] found: every check's name and largest error, and the time taken.
#[derive(Clone, Debug)]
pub struct Report {
    pub adapter: String,
    pub checks: Vec<(&'static str, f32)>,
    pub elapsed: Duration,
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let worst = self.checks.iter().map(|c| c.1).fold(0.0f32, f32::max);
        write!(
            f,
            "{} kernel runs match the CPU's answers (largest error {worst:.1e}) in {:.2} s",
            self.checks.len(),
            self.elapsed.as_secs_f64()
        )
    }
}

impl Gpu {
    /// Runs every kernel the engine uses once on tiny inputs and compares with the CPU's
    /// answers; an [`Error::SelfCheck`] names the adapter, its driver and what differed.
    pub fn self_check(&self) -> Result<Report> {
        let t0 = Instant::now();
        let mut report = verify(self, &checks(self)?)?;
        report.elapsed = t0.elapsed();
        Ok(report)
    }
}

/// `n` values in [-1, 1) from `seed` (splitmix64), so the checks need no random crate and
/// are the same on every run.
fn seeded(seed: u64, n: usize) -> Vec<f32> {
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

fn upload(gpu: &Gpu, s: Shape, data: &[f32], label: &str) -> Result<Tensor> {
    Tensor::from_data(gpu, s, data, label)
}

fn poisoned(gpu: &Gpu, s: Shape, label: &str) -> Result<Tensor> {
    let t = Tensor::new(gpu, s, label)?;
    t.poison(gpu);
    Ok(t)
}

fn check(name: &'static str, op: Op, out: Tensor, want: Vec<f32>, inputs: Vec<Tensor>) -> Check {
    Check { name, want, tol: 1e-4, allowed_off: 0.0, crop: None, op, out: Out::Tensor(out), _inputs: inputs }
}

fn conv_weights(seed: u64, cin: u32, cout: u32, k: [u32; 3]) -> ConvWeights {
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

/// Builds the checks on `gpu`: one run of each pipeline the network uses (both convolution
/// tiles, the transposed convolution's parity classes, cost volume, regression, warp, both
/// pools, element-wise and concat, input normalisation and output crop) and of the two
/// optional post-processing filters.
pub fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let mut v = Vec::new();

    // conv3d, the network's main tile (4 output groups an invocation): 8 -> 16 channels,
    // 3x3x3, bias, residual and ReLU, on 3 x 9 x 11 (x tiles of 8 and rows of 8 both partial)
    {
        let s = Shape::new(8, 3, 9, 11);
        let cw = conv_weights(1, 8, 16, [3, 3, 3]);
        let spec = ConvSpec::d3(3, 1, 1, true);
        let so = spec.out_shape(s, 16, cw.k)?;
        let x = seeded(2, s.numel());
        let res = seeded(3, so.numel());
        let (want, _) = reference::conv::conv(&x, s, &cw, &spec, Some(&res));
        let (tx, tr) = (upload(gpu, s, &x, "x")?, upload(gpu, so, &res, "residual")?);
        let out = poisoned(gpu, so, "y")?;
        let w = GpuConvWeights::new(gpu, &cw)?;
        let op = conv(gpu, (&tx).into(), (&out).into(), &w, &spec, Some((&tr).into()), None)?;
        v.push(check("conv3d 8->16 3x3x3 +residual relu", op, out, want, vec![tx, tr]));
    }
    // the Winograd convolution, both GEMM tiles: F(2x2, 3x3) (4 positions a lane) and
    // F(2x4x4, 3x3x3) (8), 16 -> 16 channels with bias and ReLU, partial tiles on every axis
    for (variant, s, k, spec) in [
        (crate::ops::winograd::Variant::F2x2, Shape::map(16, 9, 13), [1, 3, 3], ConvSpec::d2(3, 1, 1, true)),
        (crate::ops::winograd::Variant::F2x4x4, Shape::new(16, 3, 7, 9), [3, 3, 3], ConvSpec::d3(3, 1, 1, true)),
    ] {
        let cw = conv_weights(15, 16, 16, k);
        let so = spec.out_shape(s, 16, cw.k)?;
        let x = seeded(16, s.numel());
        let (want, _) = reference::conv::conv(&x, s, &cw, &spec, None);
        let tx = upload(gpu, s, &x, "x")?;
        let out = poisoned(gpu, so, "y")?;
        let slabs = std::sync::Arc::new(crate::ops::winograd::Slabs::with_sizes(gpu, 6 << 20, 6 << 20)?);
        let w = GpuConvWeights::winograd(gpu, &cw, &spec, variant, &slabs)?;
        let op = conv(gpu, (&tx).into(), (&out).into(), &w, &spec, None, None)?;
        let name = if k[0] == 1 { "conv2d 16->16 3x3 winograd F(2x2)" } else { "conv3d 16->16 3x3x3 winograd F(2x4x4)" };
        v.push(check(name, op, out, want, vec![tx]));
    }
    // conv3d, the heads' narrow tile (one output group, 3-tap rows sharing a texel window):
    // 8 -> 2 channels, dilation 1, no ReLU
    {
        let s = Shape::new(8, 3, 9, 11);
        let cw = conv_weights(4, 8, 2, [3, 3, 3]);
        let spec = ConvSpec::d3(3, 1, 1, false);
        let so = spec.out_shape(s, 2, cw.k)?;
        let x = seeded(5, s.numel());
        let (want, _) = reference::conv::conv(&x, s, &cw, &spec, None);
        let tx = upload(gpu, s, &x, "x")?;
        let out = poisoned(gpu, so, "y")?;
        let w = GpuConvWeights::new(gpu, &cw)?;
        let op = conv(gpu, (&tx).into(), (&out).into(), &w, &spec, None, None)?;
        v.push(check("conv3d 8->2 3x3x3 (narrow tile)", op, out, want, vec![tx]));
    }
    // transposed conv3d, stride 2 (eight parity classes through the convolution kernel)
    {
        let s = Shape::new(8, 2, 3, 5);
        let scale = 1.0 / (8.0f32 * 27.0).sqrt();
        let dw = DeconvWeights {
            cin: 8,
            cout: 16,
            weight: seeded(6, 8 * 16 * 27).into_iter().map(|v| v * scale).collect(),
            bias: Some(seeded(7, 16)),
        };
        let so = dw.out_shape(s);
        let x = seeded(8, s.numel());
        let (want, _) = reference::conv::deconv3d(&x, s, &dw, true, None);
        let tx = upload(gpu, s, &x, "x")?;
        let out = poisoned(gpu, so, "y")?;
        let w = GpuDeconvWeights::new(gpu, &dw)?;
        let op = deconv3d(gpu, (&tx).into(), (&out).into(), &w, true, None, None)?;
        v.push(check("deconv3d 8->16 stride 2 relu", op, out, want, vec![tx]));
    }
    // cost volume: 5 channels (the concatenation's groups straddle left and right), 6 planes
    {
        let s = Shape::map(5, 9, 11);
        let (fl, fr) = (seeded(9, s.numel()), seeded(10, s.numel()));
        let (want, so) = reference::cost_volume::cost_volume(&fl, &fr, s, 6);
        let (tl, tr) = (upload(gpu, s, &fl, "left")?, upload(gpu, s, &fr, "right")?);
        let out = poisoned(gpu, so, "cost")?;
        let op = cost_volume(gpu, (&tl).into(), (&tr).into(), (&out).into())?;
        v.push(check("cost_volume 5 ch x 6 planes", op, out, want, vec![tl, tr]));
    }
    // rows 36-37 fused: 8 + 8 channels, 7 planes, the volume's borders and masks' edges
    // overlapping at this width (every path of the kernel runs)
    {
        let s = Shape::map(8, 9, 19);
        let (fl, fr) = (seeded(12, s.numel()), seeded(13, s.numel()));
        let (volume, sv) = reference::cost_volume::cost_volume(&fl, &fr, s, 7);
        let cw = conv_weights(14, 16, 8, [3, 3, 3]);
        let (want, so) = reference::conv::conv(&volume, sv, &cw, &ConvSpec::d3(3, 1, 1, true), None);
        let (tl, tr) = (upload(gpu, s, &fl, "left")?, upload(gpu, s, &fr, "right")?);
        let out = poisoned(gpu, so, "row 37")?;
        // 8 channels: the derived convolutions run direct, the slabs stay unused
        let slabs = std::sync::Arc::new(crate::ops::winograd::Slabs::with_sizes(gpu, 1 << 12, 1 << 12)?);
        let w = GpuCostConvWeights::new(gpu, &cw, true, &slabs)?;
        let op = cost_conv(gpu, (&tl).into(), (&tr).into(), (&out).into(), &w, &[])?;
        v.push(check("cost volume + conv3d 16->8 fused", op, out, want, vec![tl, tr]));
    }
    // disparity regression: 2 channels, 6 planes of 5 x 7 upsampled x4 to 24 x 20 x 28
    {
        let s = Shape::new(2, 6, 5, 7);
        let cost: Vec<f32> = seeded(11, s.numel()).into_iter().map(|v| 4.0 * v).collect();
        let want = reference::regression::regression(&cost, s, 24, 20, 28, Regression::SoftArgmax);
        let tc = upload(gpu, s, &cost, "cost")?;
        let out = poisoned(gpu, Shape::map(2, 20, 28), "disp")?;
        let op = regression(gpu, (&tc).into(), (&out).into(), 24, Regression::SoftArgmax)?;
        v.push(check("regression soft-argmax x4", op, out, want, vec![tc]));
    }
    // warp: a 3-channel image by channel 1 of a 2-channel disparity, past both borders
    {
        let s3 = Shape::map(3, 9, 11);
        let img = seeded(12, s3.numel());
        let d: Vec<f32> = seeded(13, 2 * 9 * 11).into_iter().map(|v| (v + 1.0) * 0.5 * 19.0 - 4.0).collect();
        let want = reference::warp::warp(&img, s3, &d[9 * 11..]);
        let (ti, td) = (upload(gpu, s3, &img, "image")?, upload(gpu, Shape::map(2, 9, 11), &d, "disp")?);
        let out = poisoned(gpu, s3, "warped")?;
        let op = warp(gpu, (&ti).into(), Chans::channel(&td, 1)?, (&out).into())?;
        v.push(check("warp", op, out, want, vec![ti, td]));
    }
    // average pool 5x5 (horizontal then vertical pass) and global average pool (a reduction
    // in workgroup memory, then a broadcast)
    {
        let s = Shape::map(5, 9, 11);
        let x = seeded(14, s.numel());
        let tx = upload(gpu, s, &x, "x")?;
        let out = poisoned(gpu, s, "pooled")?;
        let op = avg_pool(gpu, (&tx).into(), (&out).into(), 5, None)?;
        v.push(check("avg_pool 5x5", op, out, reference::pool::avg_pool(&x, s, 5), vec![tx]));
        let tx = upload(gpu, s, &x, "x")?;
        let out = poisoned(gpu, s, "gap")?;
        let op = global_avg_pool(gpu, (&tx).into(), (&out).into())?;
        v.push(check("global_avg_pool", op, out, reference::pool::global_avg_pool(&x, s), vec![tx]));
    }
    // element-wise add (then ReLU) and a concat of unaligned channel ranges
    {
        let s = Shape::map(5, 9, 11);
        let (a, b) = (seeded(15, s.numel()), seeded(16, s.numel()));
        let (ta, tb) = (upload(gpu, s, &a, "a")?, upload(gpu, s, &b, "b")?);
        let out = poisoned(gpu, s, "sum")?;
        let op = ew::binary(gpu, ew::Binary::AddRelu, (&ta).into(), (&tb).into(), (&out).into())?;
        v.push(check("add_relu", op, out, reference::elementwise::add_relu(&a, &b), vec![ta, tb]));
        let (ta, tb) = (upload(gpu, s, &a, "a")?, upload(gpu, s, &b, "b")?);
        let out = poisoned(gpu, Shape::map(6, 9, 11), "cat")?;
        let op = ew::concat(gpu, &[Chans::new(&ta, 1, 3)?, Chans::new(&tb, 2, 3)?], (&out).into())?;
        let want = reference::elementwise::concat(&[
            &reference::elementwise::channels(&a, s, 1, 3),
            &reference::elementwise::channels(&b, s, 2, 3),
        ]);
        v.push(check("concat", op, out, want, vec![ta, tb]));
    }
    // input normalisation and padding (an 11 x 9 RGB image padded to 16 x 16) and the crop
    // of a padded 2-channel map back to the image's size
    {
        let (h, w, hp, wp) = (9u32, 11u32, 16u32, 16u32);
        let rgb: Vec<f32> = seeded(17, (3 * h * w) as usize).into_iter().map(|v| (v + 1.0) * 0.5).collect();
        let img = ImageUpload::new(gpu, w, h, PixelFormat::RgbF32)?;
        img.write_rgb_f32(gpu, &rgb)?;
        let out = poisoned(gpu, Shape::map(3, hp, wp), "input")?;
        let op = normalize_pad(gpu, &img, (h, w), (&out).into(), IMAGENET_MEAN, IMAGENET_STD)?;
        let want = reference::image::normalize_pad(&rgb, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
        v.push(check("normalize_pad", op, out, want, vec![]));
        let s = Shape::map(2, hp, wp);
        let x = seeded(18, s.numel());
        let tx = upload(gpu, s, &x, "padded")?;
        let out = CropOutput::new(gpu, 2, h, w)?;
        out.poison(gpu);
        let op = crop(gpu, (&tx).into(), CropFrom::same(h, w), &out)?;
        let want = reference::image::crop(&x, s, h, w);
        v.push(Check {
            name: "crop",
            want,
            tol: 1e-4,
            allowed_off: 0.0,
            crop: None,
            op,
            out: Out::Crop(out),
            _inputs: vec![tx],
        });
    }
    // the post-processing filters: a weighted median (radius 3) and the sub-pixel refinement,
    // on a two-colour scene whose disparity steps where the colour does
    {
        let (h, w, hp, wp) = (9u32, 13u32, 16u32, 16u32);
        let noise = seeded(19, (4 * h * w) as usize);
        let mut rgb = Vec::new();
        let mut rgb_r = Vec::new();
        let mut disp = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let fg = x >= 6;
                let base = if fg { [0.8, 0.3, 0.2] } else { [0.2, 0.5, 0.7] };
                // texture so the block matching has something to match
                let t = 0.15 * ((x as f32 * 1.3).sin() + (y as f32 * 0.7).cos());
                for k in 0..3 {
                    rgb.push((base[k] + t + 0.02 * noise[4 * i + k]).clamp(0.0, 1.0));
                    let xs = (x as f32 + 2.0).min(w as f32 - 1.0);
                    rgb_r.push((base[k] + 0.15 * ((xs * 1.3).sin() + (y as f32 * 0.7).cos())).clamp(0.0, 1.0));
                }
                disp.push(if x >= 7 { 6.0 } else { 2.0 } + 0.5 * noise[4 * i + 3]);
            }
        }
        let guide = reference::image::normalize_pad(&rgb, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
        let right = reference::image::normalize_pad(&rgb_r, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
        let mut dpad = vec![1000.0f32; (hp * wp) as usize];
        for y in 0..h {
            for x in 0..w {
                dpad[(y * wp + x) as usize] = disp[(y * w + x) as usize];
            }
        }
        let tg = upload(gpu, Shape::map(3, hp, wp), &guide, "guide")?;
        let tr = upload(gpu, Shape::map(3, hp, wp), &right, "right")?;
        let td = upload(gpu, Shape::map(1, hp, wp), &dpad, "disp")?;
        let filter = MedianFilter::new(3)?;
        let out = poisoned(gpu, Shape::map(1, hp, wp), "median")?;
        let op = weighted_median(gpu, Chans::channel(&td, 0)?, (&tg).into(), IMAGENET_STD, &out, h, w, filter)?;
        let want = reference::median::weighted_median(&disp, &rgb, h, w, filter);
        v.push(Check {
            name: "weighted median r3",
            want,
            tol: BRACKET,
            allowed_off: 0.05,
            crop: Some((h, w)),
            op,
            out: Out::Tensor(out),
            _inputs: vec![],
        });
        let out = poisoned(gpu, Shape::map(1, hp, wp), "refined")?;
        let op = refine(gpu, Chans::channel(&td, 0)?, (&tg).into(), (&tr).into(), IMAGENET_STD, &out, h, w)?;
        let want = reference::subpixel::refine(&disp, &rgb, &rgb_r, h, w);
        v.push(Check {
            name: "sub-pixel refinement",
            want,
            tol: 1e-3,
            allowed_off: 0.05,
            crop: Some((h, w)),
            op,
            out: Out::Tensor(out),
            _inputs: vec![tg, tr, td],
        });
    }
    Ok(v)
}

/// The first element of `got` that differs from `want`, if more than `c.allowed_off` of them
/// do: (index, got, want, how many differ).
fn mismatch(c: &Check, got: &[f32]) -> Option<(usize, f32, f32, usize)> {
    if got.len() != c.want.len() {
        return Some((got.len().min(c.want.len()), f32::NAN, f32::NAN, got.len().abs_diff(c.want.len())));
    }
    let bad = |g: f32, w: f32| !g.is_finite() || (g - w).abs() > c.tol * w.abs().max(1.0);
    let off: Vec<usize> = (0..got.len()).filter(|&i| bad(got[i], c.want[i])).collect();
    let unwritten = got.iter().any(|g| !g.is_finite());
    let allowed = (c.allowed_off * got.len() as f32) as usize;
    if unwritten || off.len() > allowed {
        let i = got.iter().position(|g| !g.is_finite()).unwrap_or(off[0]);
        return Some((i, got[i], c.want[i], off.len()));
    }
    None
}

fn read(c: &Check, gpu: &Gpu) -> Result<Vec<f32>> {
    match &c.out {
        Out::Tensor(t) => {
            let all = t.read(gpu)?;
            Ok(match c.crop {
                Some((h, w)) => reference::image::crop(&all, t.shape, h, w),
                None => all,
            })
        }
        Out::Crop(o) => o.read(gpu),
    }
}

/// Runs `checks` (all in one submission) and compares every output with its expected
/// values. Fails with [`Error::SelfCheck`] listing the checks that differ.
pub fn verify(gpu: &Gpu, checks: &[Check]) -> Result<Report> {
    let t0 = Instant::now();
    let ops: Vec<&Op> = checks.iter().map(|c| &c.op).collect();
    run(gpu, &ops)?;
    let mut failed = Vec::new();
    let mut passed = Vec::new();
    for c in checks {
        let got = read(c, gpu)?;
        match mismatch(c, &got) {
            Some((i, g, w, n)) => failed.push(format!(
                "{}: {n} of {} values wrong, e.g. element {i} is {g} instead of {w}",
                c.name,
                got.len()
            )),
            None => {
                let err = got.iter().zip(&c.want).map(|(g, w)| (g - w).abs() / w.abs().max(1.0)).fold(0.0f32, f32::max);
                passed.push((c.name, err));
            }
        }
    }
    if !failed.is_empty() {
        let driver = if gpu.info.driver.is_empty() && gpu.info.driver_info.is_empty() {
            "unknown".to_string()
        } else {
            format!("{} {}", gpu.info.driver, gpu.info.driver_info).trim().to_string()
        };
        return Err(Error::SelfCheck {
            adapter: describe(&gpu.info),
            driver,
            failed: failed.join("; "),
            of: checks.len(),
            hint: backend_hint(gpu.info.backend),
        });
    }
    Ok(Report { adapter: describe(&gpu.info), checks: passed, elapsed: t0.elapsed() })
}

#[cfg(test)]
mod tests {
    /// A machine without a Vulkan driver gets GL; the error says which driver to install.
    #[test]
    fn gl_backend_hint_names_the_driver() {
        assert!(super::backend_hint(wgpu::Backend::Gl).contains("mesa-vulkan-drivers"));
        assert_eq!(super::backend_hint(wgpu::Backend::Vulkan), "");
    }
}
