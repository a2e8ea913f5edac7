//! Joint weighted median filter of the disparity, guided by the left image: an
//! edge-aligning post-filter (not in the paper; off unless asked for). Each output pixel
//! takes the weighted median of the disparities on a `(2n + 1)^2` grid of samples around it,
//! weighted by colour similarity and distance:
//! `w(q) = exp(-|I(q) - I(p)|^2 / (2 sc^2) - |q - p|^2 / (2 ss^2))`, samples outside the
//! image dropped. Where the network's disparity spills a few pixels across an object's
//! outline, the samples of the right colour outvote it; a median, unlike a mean, does not
//! blend the two depths. (Ma et al., "Constant Time Weighted Median Filtering for Stereo
//! Matching and Beyond", ICCV 2013, use it the same way.)
//!
//! Kernel: `shaders/median.wgsl`; CPU reference: `reference::median`.

use crate::gpu::shader::{Constant, Interface, Shader};
use crate::gpu::shader::wgsl_struct;
use crate::gpu::Gpu;
use crate::error::{Error, Result};
use crate::gpu::kernel::{groups, Dispatch, Op};
use crate::gpu::tensor::{check_not_in_place, Chans};
use crate::gpu::tensor::{Shape, Tensor, View};
use crate::ops::check::{poisoned, Check, FilterScene, TopLeft};
use crate::spec::image::IMAGENET_STD;
use crate::ops::node::OpDecl;
use crate::reference;
pub use crate::spec::median::{MedianFilter, BRACKET, MAX_N, SIGMA_COLOR};

wgsl_struct! {
    struct Params {
        /// w, h, step, n
        size: [u32; 4],
        /// disparity channel, guide group, 0, 0
        src: [u32; 4],
        /// guide std (rgb), 1 / (2 sc^2)
        scale: [f32; 4],
        /// 1 / (2 ss^2), bracket width to stop at, 0, 0
        space: [f32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>().constants(&[("MAX_N", Constant::U32(MAX_N)), ("MAX_SAMPLES", Constant::U32((2 * MAX_N + 1) * (2 * MAX_N + 1)))])
}

/// `shaders/median.wgsl`.
pub static SHADER: Shader = Shader { name: "median", source: include_str!("../../shaders/median.wgsl"), interface };

/// Records `out = median(disp)` over the top-left `h x w` of the padded maps: `disp` one
/// channel, `guide` the normalised 3-channel image (`(rgb - mean) / std`, so the kernel
/// multiplies by `std` to compare colours in [0, 1] units), `out` a 1-channel map of the
/// padded size (only its top-left `h x w` is written).
#[allow(clippy::too_many_arguments)]
pub fn weighted_median(gpu: &Gpu, disp: Chans<'_>, guide: View<'_>, std: [f32; 3], out: &Tensor, h: u32, w: u32, filter: MedianFilter) -> Result<Op> {
    let (sd, sg, so) = (disp.shape(), guide.shape(), out.shape);
    let same = |a: crate::gpu::tensor::Shape, b: crate::gpu::tensor::Shape| a.d == 1 && b.d == 1 && a.h == b.h && a.w == b.w;
    if sd.c != 1 || sg.c != 3 || so.c != 1 || !same(sd, sg) || !same(sd, so) || h == 0 || w == 0 || h > sd.h || w > sd.w {
        return Err(Error::shape("weighted_median", format!("disparity {sd}, guide {sg}, output {so}, image {h}x{w}: need 1-, 3- and 1-channel 2D maps of one size, at least the image's")));
    }
    check_not_in_place("weighted_median", out, &[disp.tensor, guide.tensor])?;
    let pipeline = gpu.pipeline(&SHADER, &[], "main", &[])?;
    let ss = filter.sigma_space();
    let params = Params {
        size: [w, h, filter.step(), filter.n()],
        src: [disp.begin, guide.group, 0, 0],
        scale: [std[0], std[1], std[2], 1.0 / (2.0 * SIGMA_COLOR * SIGMA_COLOR)],
        space: [1.0 / (2.0 * ss * ss), BRACKET, 0.0, 0.0],
    };
    let ubuf = gpu.uniform(&params, "median params");
    let bind_group = gpu.bind_group(&pipeline, &[
        ("disp", wgpu::BindingResource::TextureView(&disp.tensor.view)),
        ("guide", wgpu::BindingResource::TextureView(&guide.tensor.view)),
        ("p", ubuf.as_entire_binding()),
        ("dst", wgpu::BindingResource::TextureView(&out.view)),
    ])?;
    Ok(Op {
        name: format!("{filter} {h}x{w}"),
        kind: "median",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(w, 8), groups(h, 8), 1] }],
        macs: 0,
        owned: Vec::new(),
    })
}

/// Radius 3 on the two-colour scene whose disparity steps where the colour does.
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let scene = FilterScene::new(gpu)?;
    let (h, w) = (scene.h, scene.w);
    let filter = MedianFilter::new(3)?;
    let out = poisoned(gpu, Shape::map(1, scene.hp, scene.wp), "median")?;
    let op = weighted_median(gpu, Chans::channel(&scene.padded_disp, 0)?, (&scene.guide).into(), IMAGENET_STD, &out, h, w, filter)?;
    let want = reference::median::weighted_median(&scene.disp, &scene.rgb, h, w, filter);
    let check = Check::new("weighted median r3", op, TopLeft { tensor: out, h, w }, want, scene.into_inputs());
    Ok(vec![check.tolerance(BRACKET, 0.05)])
}

pub static DECL: OpDecl = OpDecl { name: "median", shaders: &[&SHADER], checks };
