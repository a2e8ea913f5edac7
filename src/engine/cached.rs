//! The recorded graph of one input size ([`Cached`]): its upload buffers, the ops that bring
//! a pair in and take results out, the post-processing's maps; and the submissions that run it
//! whole or in parts.

use std::collections::BTreeMap;

use super::{network_size, Engine};
use crate::error::{Error, Result};
use crate::gpu::kernel::Op;
use crate::gpu::tensor::{Chans, Tensor};
use crate::gpu::Gpu;
use crate::io::RgbImage;
use crate::model::gpu::GpuGraph;
use crate::model::{graph, Config, GraphOptions, GraphOutput};
use crate::ops::image::{self as img_ops, CropFrom, CropOutput, ImageUpload, PixelFormat, IMAGENET_MEAN, IMAGENET_STD};
use crate::ops::median::{self, MedianFilter};
use crate::ops::subpixel;
use crate::ops::DeviceLayers;

/// What runs on the network's disparity before it is read (all off by default; not in the
/// paper): sub-pixel refinement, then the weighted median filter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct PostProcess {
    pub(super) subpixel: bool,
    pub(super) median: Option<MedianFilter>,
}

impl PostProcess {
    pub(super) fn any(&self) -> bool {
        self.subpixel || self.median.is_some()
    }
}

/// The ops from the graph's disparity to the answer in `out`: the sub-pixel refinement
/// into `maps.0`, then the median filter into `maps.1` (the maps [`Cached::new`] makes for
/// `post`), at the network's size `fit`, then the crop (resized to the image, `from`).
pub(super) fn answer_ops(gpu: &Gpu, graph: &GpuGraph, post: PostProcess, maps: (Option<&Tensor>, Option<&Tensor>), from: CropFrom, out: &CropOutput) -> Result<Vec<Op>> {
    let (tl, tr) = graph.inputs();
    let (h, w) = from.fit;
    let missing = || Error::Gpu("no map for the post-processing".into());
    let mut ops = Vec::new();
    let mut src = Chans::channel(disparity_of(graph)?, 0)?;
    if post.subpixel {
        let t = maps.0.ok_or_else(missing)?;
        ops.push(subpixel::refine(gpu, src, tl.into(), tr.into(), IMAGENET_STD, t, h, w)?);
        src = Chans::channel(t, 0)?;
    }
    if let Some(f) = post.median {
        let t = maps.1.ok_or_else(missing)?;
        ops.push(median::weighted_median(gpu, src, tl.into(), IMAGENET_STD, t, h, w, f)?);
        src = Chans::channel(t, 0)?;
    }
    ops.push(img_ops::crop(gpu, src, from, out)?);
    Ok(ops)
}

/// A result read back from the device: a graph output, or the post-processed disparity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(super) enum Readout {
    Graph(GraphOutput),
    PostProcessed,
}

/// Which of the network's stages a submission runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Part {
    /// The pair's upload, every stage, the readout.
    Whole,
    /// The pair's upload, every stage before the refinement, the readout (of d3): what the
    /// automatic scale's choice reads.
    ToD3,
    /// The refinement stage and the readout, after a [`Part::ToD3`] run of the same graph
    /// with no run between ([`Cached::last_run`]), so its tensors still hold that run's values.
    Refinement,
}

/// Numbers every submission of a run ([`Cached::last_run`]).
pub(super) static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

/// What a recorded graph depends on: the input size and everything that changes the ops.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct GraphKey {
    pub(super) height: u32,
    pub(super) width: u32,
    pub(super) opts: GraphOptions,
    pub(super) post: PostProcess,
    /// `f32::to_bits` of the scale.
    pub(super) scale: u32,
}

/// The recorded graph of one input size, with its upload buffers and the ops that move
/// images in (resize to the network's size + normalise + pad) and results out (crop, resized
/// back to the input size).
pub(super) struct Cached {
    pub(super) key: GraphKey,
    pub(super) graph: GpuGraph,
    pub(super) left: ImageUpload,
    pub(super) right: ImageUpload,
    pub(super) upload: [Op; 2],
    /// The network's size (the input's, or resized by the engine's scale).
    pub(super) fit: (u32, u32),
    /// The post-processing's outputs at the graph's padded size: the sub-pixel refinement's
    /// (with `--subpixel`) and the median filter's (with `--median`).
    pub(super) post_maps: (Option<Tensor>, Option<Tensor>),
    /// Every full-resolution output, cropped into a compact buffer (by the ops that write
    /// it); with post-processing also the processed left disparity.
    pub(super) crops: BTreeMap<Readout, (CropOutput, Vec<Op>)>,
    /// The number ([`RUNS`]) of the last submission that ran on this graph.
    pub(super) last_run: std::sync::atomic::AtomicU64,
}

impl Cached {
    #[allow(clippy::too_many_arguments)]
    pub(super) fn new(gpu: &Gpu, weights: &DeviceLayers, config: &Config, key: GraphKey) -> Result<Cached> {
        let GraphKey { height: h, width: w, opts, post, scale } = key;
        let fit = network_size(h, w, f32::from_bits(scale));
        let (hp, wp) = config.padded(fit.0, fit.1);
        let graph = GpuGraph::new(gpu, weights, graph::build(config, hp, wp, opts)?)?;
        let left = ImageUpload::new(gpu, w, h, PixelFormat::RgbF32)?;
        let right = ImageUpload::new(gpu, w, h, PixelFormat::RgbF32)?;
        let (tl, tr) = graph.inputs();
        let upload = [
            img_ops::normalize_pad(gpu, &left, fit, tl.into(), IMAGENET_MEAN, IMAGENET_STD)?,
            img_ops::normalize_pad(gpu, &right, fit, tr.into(), IMAGENET_MEAN, IMAGENET_STD)?,
        ];
        let mut crops = BTreeMap::new();
        for name in [GraphOutput::Disp1, GraphOutput::Disp2, GraphOutput::Disp3, GraphOutput::DispRefined, GraphOutput::Occlusion, GraphOutput::Confidence] {
            if let Some(t) = graph.output(name) {
                let out = CropOutput::new(gpu, t.shape.c, h, w)?;
                let is_disparity = !matches!(name, GraphOutput::Occlusion | GraphOutput::Confidence);
                let op = img_ops::crop(gpu, t.into(), crop_from(fit, w, is_disparity), &out)?;
                crops.insert(Readout::Graph(name), (out, vec![op]));
            }
        }
        let map = |on: bool, label| -> Result<Option<Tensor>> {
            if !on {
                return Ok(None);
            }
            Ok(Some(Tensor::new(gpu, disparity_of(&graph)?.shape.with_c(1), label)?))
        };
        let post_maps = (map(post.subpixel, "disp_subpixel")?, map(post.median.is_some(), "disp_median")?);
        if post.any() {
            let out = CropOutput::new(gpu, 1, h, w)?;
            let ops = answer_ops(gpu, &graph, post, (post_maps.0.as_ref(), post_maps.1.as_ref()), crop_from(fit, w, true), &out)?;
            crops.insert(Readout::PostProcessed, (out, ops));
        }
        Ok(Cached { key, graph, left, right, upload, fit, post_maps, crops, last_run: Default::default() })
    }

    /// Device memory of the post-processing's maps.
    pub(super) fn post_bytes(&self) -> u64 {
        [&self.post_maps.0, &self.post_maps.1].iter().filter_map(|t| t.as_ref()).map(|t| t.shape.bytes()).sum()
    }
}

/// How a network output of size `fit` goes back to an image `w` px wide: resized, and
/// disparities (`is_disparity`) multiplied by `w / w'` as they scale with the image.
pub(super) fn crop_from(fit: (u32, u32), w: u32, is_disparity: bool) -> CropFrom {
    CropFrom { fit, gain: if is_disparity { w as f32 / fit.1 as f32 } else { 1.0 } }
}

/// The graph's answer: the refined left disparity, or d3 (channel 0) without refinement.
pub(super) fn disparity_of(graph: &GpuGraph) -> Result<&crate::gpu::tensor::Tensor> {
    graph.output(GraphOutput::DispRefined).or_else(|| graph.output(GraphOutput::Disp3)).ok_or_else(|| Error::Gpu("graph has no disparity output".into()))
}

impl Engine {
    /// Uploads the pair, runs the network and crops the outputs `crops` in one submission.
    pub(super) fn run(&self, c: &Cached, left: &RgbImage, right: &RgbImage, crops: &[Readout]) -> Result<u64> {
        self.run_part(c, Some((left, right)), crops, Part::Whole)
    }

    /// [`Engine::run`] of `part` of the network: the pair uploaded first (`pair`) unless the
    /// part is the refinement, which goes on from a [`Part::ToD3`] run of the same graph.
    /// Returns the run's number ([`Cached::last_run`]).
    pub(super) fn run_part(&self, c: &Cached, pair: Option<(&RgbImage, &RgbImage)>, crops: &[Readout], part: Part) -> Result<u64> {
        let upload: &[Op] = match pair {
            Some((left, right)) => {
                c.left.write_rgb_f32(&self.gpu, &left.data)?;
                c.right.write_rgb_f32(&self.gpu, &right.data)?;
                &c.upload
            }
            None => &[],
        };
        let mut ops: Vec<&Op> = Vec::new();
        for name in crops {
            let (_, o) = c.crops.get(name).ok_or_else(|| Error::Gpu(format!("graph has no output {name:?}")))?;
            ops.extend(o);
        }
        let id = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        c.last_run.store(id, std::sync::atomic::Ordering::Relaxed);
        self.submit_part(&c.graph, upload, ops, part)?;
        Ok(id)
    }

    /// The one submission of a run: the ops that bring the pair in, the network, the ops that
    /// take the results out (errors the device reports on it, a lost device included, are
    /// values).
    pub(super) fn submit<'a>(&self, graph: &GpuGraph, upload: impl IntoIterator<Item = &'a Op>, readout: impl IntoIterator<Item = &'a Op>) -> Result<()> {
        self.submit_part(graph, upload, readout, Part::Whole)
    }

    /// [`Engine::submit`] of the network's stages that `part` names.
    pub(super) fn submit_part<'a>(&self, graph: &GpuGraph, upload: impl IntoIterator<Item = &'a Op>, readout: impl IntoIterator<Item = &'a Op>, part: Part) -> Result<()> {
        self.gpu.scoped("running the network", || {
            let mut enc = self.gpu.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                upload.into_iter().for_each(|op| op.encode(&mut pass));
            }
            match part {
                Part::Whole => graph.encode(&mut enc, None),
                Part::ToD3 => graph.encode_stages(&mut enc, None, |stage| stage != graph::REFINEMENT),
                Part::Refinement => graph.encode_stages(&mut enc, None, |stage| stage == graph::REFINEMENT),
            }
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                readout.into_iter().for_each(|op| op.encode(&mut pass));
            }
            self.gpu.queue.submit([enc.finish()]);
            Ok(())
        })
    }
}
