//! Sub-pixel refinement of the disparity by block matching around it: a classical polish
//! after the network (not in the paper; off unless asked for). The network regresses
//! disparity from a cost volume at a quarter of the resolution; on real photographs its
//! answer inside objects is often off by a fraction of a pixel. This stage matches the
//! full-resolution images again, as block matchers refine their integer disparities: for
//! pixel p with disparity d, the 9 x 9 window of grey values around p in the left image
//! against the right image sampled (linearly) at the same pixels shifted by d + o,
//! o = -1, 0, +1; c(o) = 1 - ZNCC. Where the window has texture (grey variance over
//! [`MIN_VARIANCE`]) and the three costs are convex (c(-1) - 2 c(0) + c(1) over
//! [`MIN_CURVATURE`]), d moves to the vertex of the parabola through them, at most 1 px.
//! Window pixels whose samples would leave the right image do not count; a pixel whose own
//! samples would is copied.
//!
//! ZNCC is invariant to gain and offset between the views. The stage cannot fix errors of
//! more than about a pixel, and in textureless or occluded areas it leaves the network's
//! answer alone (or, where the costs happen to be convex, moves it by noise).
//!
//! Kernel: `shaders/subpixel.wgsl`; CPU reference: `reference::subpixel`; Python mirror:
//! `weights-tools/drnet_tools/engine_ops.py: subpixel_refine`.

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
pub use crate::spec::subpixel::{DESCRIPTION, GREY, MIN_CURVATURE, MIN_VARIANCE, RADIUS};

wgsl_struct! {
    struct Params {
        /// w, h, window half-size r, disparity channel
        size: [u32; 4],
        /// image std (rgb), 0
        scale: [f32; 4],
        /// least curvature, least variance, 0, 0
        gate: [f32; 4],
    }
}

fn interface() -> Interface {
    Interface::of::<Params>().constants(&[("GREY", Constant::Vec3F32(GREY))])
}

/// `shaders/subpixel.wgsl`.
pub static SHADER: Shader = Shader { name: "subpixel", source: include_str!("../../shaders/subpixel.wgsl"), interface };

/// Records `out = refine(disp)` over the top-left `h x w` of the padded maps: `disp` one
/// channel, `left`/`right` the normalised 3-channel images (`(rgb - mean) / std`; the kernel
/// multiplies by `std`), `out` a 1-channel map of the padded size (only its top-left
/// `h x w` is written).
#[allow(clippy::too_many_arguments)]
pub fn refine(gpu: &Gpu, disp: Chans<'_>, left: View<'_>, right: View<'_>, std: [f32; 3], out: &Tensor, h: u32, w: u32) -> Result<Op> {
    let (sd, sl, sr, so) = (disp.shape(), left.shape(), right.shape(), out.shape);
    let same = |a: crate::gpu::tensor::Shape, b: crate::gpu::tensor::Shape| a.d == 1 && b.d == 1 && a.h == b.h && a.w == b.w;
    if sd.c != 1 || sl.c != 3 || sr.c != 3 || so.c != 1 || left.group != 0 || right.group != 0
        || !same(sd, sl) || !same(sd, sr) || !same(sd, so) || h == 0 || w == 0 || h > sd.h || w > sd.w {
        return Err(Error::shape("subpixel", format!("disparity {sd}, left {sl}, right {sr}, output {so}, image {h}x{w}: need a 1-channel disparity, two 3-channel images and a 1-channel output, 2D maps of one size, at least the image's")));
    }
    check_not_in_place("subpixel", out, &[disp.tensor, left.tensor, right.tensor])?;
    let pipeline = gpu.pipeline(&SHADER, &[], "main", &[])?;
    let params = Params {
        size: [w, h, RADIUS, disp.begin],
        scale: [std[0], std[1], std[2], 0.0],
        gate: [MIN_CURVATURE, MIN_VARIANCE, 0.0, 0.0],
    };
    let ubuf = gpu.uniform(&params, "subpixel params");
    let bind_group = gpu.bind_group(&pipeline, &[
        ("disp", wgpu::BindingResource::TextureView(&disp.tensor.view)),
        ("gl", wgpu::BindingResource::TextureView(&left.tensor.view)),
        ("gr", wgpu::BindingResource::TextureView(&right.tensor.view)),
        ("p", ubuf.as_entire_binding()),
        ("dst", wgpu::BindingResource::TextureView(&out.view)),
    ])?;
    Ok(Op {
        name: format!("subpixel {h}x{w}"),
        kind: "subpixel",
        dispatches: vec![Dispatch { pipeline, bind_group, workgroups: [groups(w, 8), groups(h, 8), 1] }],
        macs: 0,
        owned: Vec::new(),
    })
}

/// On the two-colour scene whose disparity steps where the colour does (the right view is the
/// left shifted by about 2 px).
fn checks(gpu: &Gpu) -> Result<Vec<Check>> {
    let scene = FilterScene::new(gpu)?;
    let (h, w) = (scene.h, scene.w);
    let out = poisoned(gpu, Shape::map(1, scene.hp, scene.wp), "refined")?;
    let op = refine(gpu, Chans::channel(&scene.padded_disp, 0)?, (&scene.guide).into(), (&scene.right).into(), IMAGENET_STD, &out, h, w)?;
    let want = reference::subpixel::refine(&scene.disp, &scene.rgb, &scene.rgb_right, h, w);
    let check = Check::new("sub-pixel refinement", op, TopLeft { tensor: out, h, w }, want, scene.into_inputs());
    Ok(vec![check.tolerance(1e-3, 0.05)])
}

pub static DECL: OpDecl = OpDecl { name: "subpixel", shaders: &[&SHADER], checks };
