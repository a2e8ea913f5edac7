//! The library's front door: an [`Engine`] holds a device, the folded weights on it and the
//! recorded graph of the last input size; [`Engine::infer`] takes two RGB images of any
//! (equal) size and returns disparity, occlusion and, with a focal length and baseline, depth.
//!
//! ```no_run
//! use drnet_wgpu::{io::load_rgb, Engine, Gpu, GpuOptions, InferOptions};
//! let gpu = std::sync::Arc::new(Gpu::new(&GpuOptions::default())?);
//! let engine = Engine::from_file(gpu, "weights/drnet-default.safetensors".as_ref())?;
//! let left = load_rgb("left.png")?;
//! let right = load_rgb("right.png")?;
//! let out = engine.infer(&left, &right, &InferOptions::default())?;
//! let depth = out.depth(700.0, 0.12); // metres, from focal (px) and baseline (m)
//! # Ok::<(), drnet_wgpu::Error>(())
//! ```

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use crate::gpu::memory::MemoryNeed;
use crate::gpu::Gpu;
use crate::io::RgbImage;
use crate::error::{Error, Result};
use crate::model::gpu::{self as gpu_graph, GpuGraph};
use crate::ops::DeviceLayers;
use crate::gpu::kernel::Op;
use crate::model::{graph, Config, GraphOptions, GraphOutput, Network, WeightFile};
use crate::gpu::tensor::Chans;
use crate::ops::conv::Winograd;
use crate::ops::median::MedianFilter;
use crate::spec::Regression;
use crate::ops::image::{self as img_ops, CropOutput, IMAGENET_MEAN, IMAGENET_STD};
use crate::gpu::tensor::Shape;

mod auto_scale;
mod cached;
mod estimate;

pub use self::auto_scale::{lr_consistency, AUTO_MARGIN, AUTO_QUANTILE, AUTO_SCALES};
pub use self::estimate::{Estimate, CALIBRATION_SIZE};
use self::auto_scale::lower_quantile;
use self::cached::{answer_ops, crop_from, Cached, GraphKey, Part, PostProcess, Readout};

/// What to compute and read back beyond the left disparity (and occlusion).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InferOptions {
    /// Also return the right view's disparity (from d3).
    pub right_disparity: bool,
    /// Also run heads 1 and 2 and return d1, d2, d3 (both views) in `Output::heads`.
    pub all_heads: bool,
    /// Also return each pixel's confidence ([`Output::confidence`]).
    pub confidence: bool,
}

/// Where [`Engine::infer_gpu`] writes: the application's buffers (STORAGE usage, `w * h` f32
/// each, row-major).
#[derive(Clone, Copy, Debug)]
pub struct OutputBuffers<'a> {
    /// The left disparity (refined when the model refines, then post-processed as the engine
    /// is set up).
    pub disparity: &'a wgpu::Buffer,
    /// The occlusion probability (models with refinement).
    pub occlusion: Option<&'a wgpu::Buffer>,
    /// The confidence of the disparity ([`Output::confidence`]).
    pub confidence: Option<&'a wgpu::Buffer>,
    /// The right view's disparity ([`Output::disparity_right`]: d3's right channel), for a
    /// left-right check.
    pub disparity_right: Option<&'a wgpu::Buffer>,
}

/// Results at the input size, row-major H x W.
#[derive(Clone, Debug, Default)]
pub struct Output {
    pub width: u32,
    pub height: u32,
    /// Left-view disparity in pixels (refined when the model has refinement, else d3;
    /// then through the engine's post-processing: [`Engine::with_subpixel`],
    /// [`Engine::with_median`]).
    pub disparity: Vec<f32>,
    /// Occlusion probability (models with refinement).
    pub occlusion: Option<Vec<f32>>,
    /// With [`InferOptions::confidence`]: how sure the network is of each pixel's disparity, in
    /// [0, 1]: the probability mass of its last regression (d3's, left view) within about
    /// [`crate::spec::CONFIDENCE_RADIUS`] px of d3's answer, at the network's scale. Not in the
    /// paper. Low at depth edges, in repeated or missing texture and where the pair disagrees.
    pub confidence: Option<Vec<f32>>,
    /// Right-view disparity (d3, channel 1), when asked for.
    pub disparity_right: Option<Vec<f32>>,
    /// d1, d2, d3 (2 x H x W: left, right view), when asked for.
    pub heads: BTreeMap<GraphOutput, Vec<f32>>,
    /// The scale the network ran at for this answer (the engine's, or the one its automatic
    /// choice kept: [`Engine::with_auto_scale`]).
    pub scale: f32,
    /// With the automatic scale: each scale the network ran at and the left-right
    /// inconsistency of its d3 ([`lr_consistency`], px), in the order they ran.
    pub scale_trials: Vec<(f32, f32)>,
}

impl Output {
    /// The top of the answer's disparity range as the network saw it: the [`AUTO_QUANTILE`]
    /// quantile of the disparity, times the scale the network ran at (compare it with
    /// [`Engine::disparity_limit`]).
    pub fn range_top(&self) -> f32 {
        self.scale * lower_quantile(&self.disparity, AUTO_QUANTILE)
    }

    /// Depth `f * B / d` in the unit of `baseline`, 0 where the disparity is not positive.
    pub fn depth(&self, focal_px: f32, baseline: f32) -> Vec<f32> {
        self.disparity.iter().map(|&d| if d > 0.0 { focal_px * baseline / d } else { 0.0 }).collect()
    }
}

/// The size of a stereo pair, or why it is not one.
fn check_pair(left: &RgbImage, right: &RgbImage) -> Result<(u32, u32)> {
    // (u32 sizes from here on: textures and uniforms use them)
    if (left.width, left.height) != (right.width, right.height) {
        return Err(Error::InvalidArgument(format!(
            "left image is {}x{}, right image is {}x{}: a stereo pair must have equal sizes",
            left.width, left.height, right.width, right.height)));
    }
    if left.width == 0 || left.height == 0 {
        return Err(Error::InvalidArgument("empty image".into()));
    }
    Ok((left.height as u32, left.width as u32))
}

/// The network's size for an `h x w` input at `scale`: each side times the scale, rounded
/// half away from zero, at least 1 px (`weights-tools/drnet_tools/engine_ops.py: network_size` mirrors it).
/// A side past `u32::MAX` saturates; [`Engine::check_size`] refuses such sizes first.
pub fn network_size(h: u32, w: u32, scale: f32) -> (u32, u32) {
    let side = |n: u32| ((n as f64 * scale as f64).round() as u32).max(1);
    (side(h), side(w))
}

/// The largest image side the engine takes (before any device limit): sizes and byte counts
/// of every buffer stay far from integer overflow.
pub const MAX_SIDE: u32 = 1 << 20;

/// StereoDRNet on one device.
pub struct Engine {
    gpu: Arc<Gpu>,
    net: Network,
    weights: DeviceLayers,
    winograd: Winograd,
    cache: Mutex<Option<Cached>>,
    regression: Regression,
    post: PostProcess,
    scale: f32,
    auto_scale: bool,
    max_memory: Option<u64>,
    pub metadata: BTreeMap<String, String>,
}

/// The range of [`Engine::with_scale`].
pub const SCALE_RANGE: std::ops::RangeInclusive<f32> = 0.25..=4.0;

impl Engine {
    /// Loads a weight file (see `weights-tools/export.py`) onto `gpu`.
    pub fn from_file(gpu: Arc<Gpu>, path: &Path) -> Result<Engine> {
        Engine::new(gpu, &WeightFile::open(path)?).map_err(crate::model::weights::in_file(path))
    }

    pub fn from_bytes(gpu: Arc<Gpu>, bytes: &[u8]) -> Result<Engine> {
        Engine::new(gpu, &WeightFile::from_bytes(bytes)?)
    }

    pub fn new(gpu: Arc<Gpu>, file: &WeightFile) -> Result<Engine> {
        let net = Network::load(file)?;
        let weights = gpu_graph::pack(&gpu, &net, Winograd::Default)?;
        Ok(Engine {
            gpu,
            net,
            weights,
            winograd: Winograd::Default,
            cache: Mutex::new(None),
            regression: Regression::default(),
            post: PostProcess::default(),
            scale: 1.0,
            auto_scale: false,
            max_memory: None,
            metadata: file.metadata.clone(),
        })
    }

    /// The same engine running its convolutions with the algorithms `policy` picks (default
    /// [`Winograd::Default`], the one within every tested accuracy bound; see [`Winograd`] and
    /// docs/usage.md). The weights are packed again when it changes.
    pub fn with_winograd(mut self, policy: Winograd) -> Result<Engine> {
        if policy != self.winograd {
            *self.cache.get_mut().unwrap_or_else(|e| e.into_inner()) = None;
            self.weights = gpu_graph::pack(&self.gpu, &self.net, policy)?;
            self.winograd = policy;
        }
        Ok(self)
    }

    pub fn winograd(&self) -> Winograd {
        self.winograd
    }

    /// The same engine regressing disparities over `regression` (default: all disparities, as
    /// the paper; see [`Regression`]).
    pub fn with_regression(mut self, regression: Regression) -> Engine {
        self.regression = regression;
        self
    }

    pub fn regression(&self) -> Regression {
        self.regression
    }

    /// The same engine passing its disparity through a joint weighted median filter guided
    /// by the left image (see [`median`]; `None`, the default, returns the network's output).
    /// With [`Engine::with_subpixel`] too, the filter runs on the refined disparity.
    pub fn with_median(mut self, filter: Option<MedianFilter>) -> Engine {
        self.post.median = filter;
        self
    }

    pub fn median(&self) -> Option<MedianFilter> {
        self.post.median
    }

    /// The same engine refining its disparity to sub-pixel precision by local matching of
    /// the two images (see [`subpixel`]; off by default).
    pub fn with_subpixel(mut self, on: bool) -> Engine {
        self.post.subpixel = on;
        self
    }

    pub fn subpixel(&self) -> bool {
        self.post.subpixel
    }

    /// The same engine running the network on the images resized by `scale` (both sides;
    /// default 1): the outputs come back at the input size, disparities in the input's pixels.
    /// Not in the paper. A network sees disparities and structures at the scale it was
    /// trained at best; `scale` times the pair's largest disparity must stay below the
    /// model's `maxdisp`, so a scale under 1 also fits pairs whose disparities exceed it.
    /// Post-processing runs at the network's size. `scale` must lie in [`SCALE_RANGE`].
    pub fn with_scale(mut self, scale: f32) -> Result<Engine> {
        if !SCALE_RANGE.contains(&scale) {
            return Err(Error::InvalidArgument(format!("scale {scale}: need {}..={}", SCALE_RANGE.start(), SCALE_RANGE.end())));
        }
        self.scale = scale;
        Ok(self)
    }

    pub fn scale(&self) -> f32 {
        self.scale
    }

    /// The same engine choosing the scale per pair in [`Engine::infer`] (off by default; the
    /// command line's `infer` and `eval` turn it on): the network runs at the engine's scale,
    /// then at each further multiple of it in [`AUTO_SCALES`] that the pair's disparity range
    /// allows (see [`AUTO_QUANTILE`]) and that fits the device's memory, and the answer whose
    /// d3 is the most consistent between the two views ([`lr_consistency`]) is kept. Not in
    /// the paper; `weights/README.md` says how the rule was derived (on synthetic scenes) and
    /// what it does. The choice reads d3, so a later candidate runs without the refinement
    /// first, and its refinement runs only if it is kept: both scales cost 1 + 1.5^2 = 3.25 runs
    /// when 1.5 is kept, about 2.95 when 1 is (the refinement is 10-13 % of a run on lavapipe).
    /// [`Engine::infer_gpu`] refuses an engine with it on (it reads nothing back to choose
    /// by); the other paths run at [`Engine::scale`].
    pub fn with_auto_scale(mut self, on: bool) -> Engine {
        self.auto_scale = on;
        self
    }

    pub fn auto_scale(&self) -> bool {
        self.auto_scale
    }

    /// The same engine refusing a run whose device memory (the weights, the graph's planned
    /// activations, its upload and output buffers) would exceed `bytes` (CLI: `--max-memory`),
    /// with [`Error::OutOfMemory`] before anything is allocated. Without a cap the device's
    /// own limits apply (see [`crate::gpu::memory`]).
    pub fn with_max_memory(mut self, bytes: Option<u64>) -> Engine {
        self.max_memory = bytes;
        self
    }

    pub fn max_memory(&self) -> Option<u64> {
        self.max_memory
    }

    /// The network's size `(h', w')` and padded size `(hp, wp)` for an `h x w` input at the
    /// engine's scale, or why there is none (empty, or past [`MAX_SIDE`]).
    pub fn sizes(&self, h: u32, w: u32) -> Result<((u32, u32), (u32, u32))> {
        self.sizes_at(h, w, self.scale)
    }

    fn sizes_at(&self, h: u32, w: u32, scale: f32) -> Result<((u32, u32), (u32, u32))> {
        if h == 0 || w == 0 {
            return Err(Error::InvalidArgument(format!("empty image ({w}x{h})")));
        }
        if h > MAX_SIDE || w > MAX_SIDE {
            return Err(Error::InvalidArgument(format!("a {w}x{h} image is over the largest side the engine takes ({MAX_SIDE} px)")));
        }
        let fit = network_size(h, w, scale);
        Ok((fit, self.net.config.padded(fit.0, fit.1)))
    }

    /// What a run on an `h x w` pair with graph options `opts` holds on the device, from the
    /// memory plan, without allocating: the weights (already there), the activations, the
    /// image uploads, the post-processing's maps and the output buffers.
    pub fn memory_need(&self, h: u32, w: u32, opts: GraphOptions) -> Result<MemoryNeed> {
        self.need_at(h, w, opts, self.scale)
    }

    fn need_at(&self, h: u32, w: u32, opts: GraphOptions, scale: f32) -> Result<MemoryNeed> {
        let (_, (hp, wp)) = self.sizes_at(h, w, scale)?;
        let graph = graph::build(&self.net.config, hp, wp, opts)?;
        let (plan, largest_name, largest) = GpuGraph::memory_plan(&self.gpu, &self.weights, &graph)?;
        let scaled = if scale != 1.0 { format!(" at scale {scale}") } else { String::new() };
        let mut need = MemoryNeed::new(format!("a {w}x{h} pair{scaled} (network at {wp}x{hp})"));
        need.add("weights", self.weight_bytes(), "weight buffer", self.weights.largest_buffer());
        need.add("activations", plan.bytes(), largest_name, largest);
        let image = 4 * 3 * w as u64 * h as u64;
        need.add("image uploads", 2 * image, "image upload", image);
        let map = 16 * hp as u64 * wp as u64;
        let maps = self.post.subpixel as u64 + self.post.median.is_some() as u64;
        need.add("post-processing maps", maps * map, "post-processing map", map);
        // the crops of every output the graph keeps (d3: 2 channels, the refined disparity
        // and occlusion: 1 each, heads 1-2 with all_heads, the confidence: 2, the
        // post-processed answer), and
        // the largest one's readback buffer
        let plane = 4 * w as u64 * h as u64;
        let refine = self.net.config.refinement as u64;
        let crops = plane * (2 + 2 * refine + 4 * opts.all_heads as u64 + 2 * opts.confidence as u64 + self.post.any() as u64);
        need.add("output buffers", crops + 2 * plane, "output buffer", 2 * plane);
        Ok(need)
    }

    /// Checks, before anything is allocated, that a run on an `h x w` pair fits: the sizes
    /// (see [`Engine::sizes`]), the device's texture limits and its memory (the weights and
    /// what [`Engine::memory_need`] adds, under the device's memory, its largest allocation
    /// and the engine's cap). The error says what would fit: a smaller scale, a smaller
    /// maxdisp, a device with more memory. [`Engine::infer`] checks this itself; call it to
    /// refuse a large input before decoding it.
    pub fn check_size(&self, h: u32, w: u32) -> Result<()> {
        let opts = self.graph_options();
        self.check_need(h, w, opts, self.scale, self.freed_for(h, w, opts, self.scale))
    }

    /// The device memory the cached graph frees when a run on an `h x w` pair at `scale` with
    /// `opts` replaces it (0 when that run would use it).
    fn freed_for(&self, h: u32, w: u32, opts: GraphOptions, scale: f32) -> u64 {
        let cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        let same = |c: &Cached| (c.key.height, c.key.width, c.key.opts, c.key.scale) == (h, w, opts, scale.to_bits());
        cache.as_ref().filter(|c| !same(c)).map_or(0, |c| c.graph.activation_bytes() + c.post_bytes())
    }

    /// [`Engine::check_size`] for graph options `opts` at `scale`, with `freed` bytes of this
    /// process's tensors (a cached graph that goes before the new one is built) available again.
    fn check_need(&self, h: u32, w: u32, opts: GraphOptions, scale: f32, freed: u64) -> Result<()> {
        let mut need = self.need_at(h, w, opts, scale)?;
        need.freed = freed;
        // the other tensors this process holds (on a device with a fixed heap they count)
        let in_use = crate::gpu::tensor::live_texture_bytes().saturating_sub(freed);
        let fits = |n: &MemoryNeed| self.gpu.check_memory(n, in_use, self.max_memory, "").is_ok();
        if fits(&need) {
            return Ok(());
        }
        // what would fit: the largest smaller scale among a few
        let smaller = [0.75f32, 0.5, 0.375, 0.25]
            .iter()
            .map(|f| (f * scale * 1000.0).round() / 1000.0)
            .filter(|s| SCALE_RANGE.contains(s))
            .find_map(|s| {
                let n = MemoryNeed { freed, ..self.need_at(h, w, opts, s).ok()? };
                fits(&n).then(|| (s, n.bytes()))
            });
        let mut hint = match smaller {
            Some((s, b)) => format!("run the network at a smaller scale (--scale {s}, Engine::with_scale: about {} in all)", crate::error::mib(b)),
            None => "run the network at a smaller scale (--scale, Engine::with_scale)".to_string(),
        };
        hint += &format!(", with weights of a smaller maxdisp (these: {}), or on a GPU with more memory", self.net.config.maxdisp);
        if self.max_memory.is_some() {
            hint += ", or raise --max-memory";
        }
        self.gpu.check_memory(&need, in_use, self.max_memory, &hint)
    }

    /// The options of the graph `infer` runs (this engine's regression, no extra heads):
    /// what to pass to [`Engine::with_graph`] to build or drive that same graph.
    pub fn graph_options(&self) -> GraphOptions {
        GraphOptions { regression: self.regression, ..Default::default() }
    }

    pub fn config(&self) -> &Config {
        &self.net.config
    }

    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    pub fn network(&self) -> &Network {
        &self.net
    }

    /// Device memory of the weights.
    pub fn weight_bytes(&self) -> u64 {
        self.weights.bytes()
    }

    /// Runs `f` on the recorded graph for an `h x w` input (the network at
    /// [`network_size`]`(h, w, scale)`), building it (and planning its
    /// memory) only when the size, scale or options change.
    fn with_cached<T>(&self, h: u32, w: u32, opts: GraphOptions, scale: f32, f: impl FnOnce(&Cached) -> Result<T>) -> Result<T> {
        let key = GraphKey { height: h, width: w, opts, post: self.post, scale: scale.to_bits() };
        let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        if cache.as_ref().is_none_or(|c| c.key != key) {
            // free the old graph's textures before allocating the new ones
            *cache = None;
            self.check_need(h, w, opts, scale, 0)?;
            let what = format!("allocating the graph for a {w}x{h} pair");
            *cache = Some(self.gpu.scoped(&what, || Cached::new(&self.gpu, &self.weights, &self.net.config, key))?);
        }
        f(cache.as_ref().unwrap())
    }

    /// The recorded graph for an `h x w` input (built on first use): its input tensors are the
    /// normalised, padded images and its outputs stay on the device until read, for apps
    /// that drive the network themselves (`GpuGraph::encode`) or read intermediates.
    pub fn with_graph<T>(&self, h: u32, w: u32, opts: GraphOptions, f: impl FnOnce(&GpuGraph) -> Result<T>) -> Result<T> {
        self.with_graph_and_post(h, w, opts, |g, _, _| f(g))
    }

    /// Like [`Engine::with_graph`], with the ops of the engine's post-processing too: the
    /// sub-pixel refinement and the median filter as set up, from the graph's disparity to the
    /// answer's crop, in order (empty without post-processing), and the device memory they
    /// use beyond the graph's plan. For timing the whole answer (`drnet-wgpu bench`).
    pub fn with_graph_and_post<T>(&self, h: u32, w: u32, opts: GraphOptions, f: impl FnOnce(&GpuGraph, &[Op], u64) -> Result<T>) -> Result<T> {
        self.with_cached(h, w, opts, self.scale, |c| {
            let ops = c.crops.get(&Readout::PostProcessed).map_or(&[][..], |(_, ops)| ops.as_slice());
            f(&c.graph, ops, c.post_bytes())
        })
    }

    /// Runs the graph with every head and the intermediates kept, and reads back `names`
    /// (graph outputs, at the padded size, uncropped): for parity tests and debugging.
    pub fn trace(&self, left: &RgbImage, right: &RgbImage, names: &[GraphOutput]) -> Result<BTreeMap<GraphOutput, (Shape, Vec<f32>)>> {
        let (h, w) = check_pair(left, right)?;
        let gpu = &self.gpu;
        self.with_cached(h, w, GraphOptions { all_heads: true, intermediates: true, confidence: true, ..self.graph_options() }, self.scale, |c| {
            self.run(c, left, right, &[])?;
            let g = &c.graph;
            let mut out = BTreeMap::new();
            for &name in names {
                let t = g.output(name).ok_or_else(|| Error::InvalidArgument(format!("the graph has no output '{name}'")))?;
                out.insert(name, (t.shape, t.read(gpu)?));
            }
            Ok(out)
        })
    }

    /// The GPU-resident path: a stereo pair already in the application's 2D textures (`w x h`,
    /// any float-sampleable format, RGB in [0, 1]) in, and the answer written into the
    /// application's buffers ([`OutputBuffers`]) with no readback. The work is submitted on the
    /// engine's queue before this returns; later submissions that read the buffers see the
    /// results.
    pub fn infer_gpu(&self, left: &wgpu::TextureView, right: &wgpu::TextureView, w: u32, h: u32, out: OutputBuffers<'_>) -> Result<()> {
        if w == 0 || h == 0 {
            return Err(Error::InvalidArgument("empty image".into()));
        }
        let refine = self.net.config.refinement;
        if out.occlusion.is_some() && !refine {
            return Err(Error::InvalidArgument("this model has no refinement, so no occlusion output".into()));
        }
        if self.auto_scale {
            return Err(Error::InvalidArgument("the automatic scale chooses from the answers read back (Engine::infer): \
                infer_gpu needs a fixed one (Engine::with_auto_scale(false))".into()));
        }
        let gpu = &self.gpu;
        let opts = GraphOptions { confidence: out.confidence.is_some(), ..self.graph_options() };
        self.with_cached(h, w, opts, self.scale, |c| {
            let g = &c.graph;
            let (tl, tr) = g.inputs();
            let upload = [
                img_ops::normalize_pad_texture(gpu, left, w, h, c.fit, tl.into(), IMAGENET_MEAN, IMAGENET_STD)?,
                img_ops::normalize_pad_texture(gpu, right, w, h, c.fit, tr.into(), IMAGENET_MEAN, IMAGENET_STD)?,
            ];
            let disp_out = CropOutput::from_buffer(out.disparity.clone(), 1, h, w)?;
            let maps = (c.post_maps.0.as_ref(), c.post_maps.1.as_ref());
            let mut crops = answer_ops(gpu, g, self.post, maps, crop_from(c.fit, w, true), &disp_out)?;
            // (output, its channel: the left view's unless said, whether its values are disparities)
            let extra = [(GraphOutput::Occlusion, out.occlusion, 0, false), (GraphOutput::Confidence, out.confidence, 0, false), (GraphOutput::Disp3, out.disparity_right, 1, true)];
            for (name, buffer, channel, is_disparity) in extra {
                if let Some(b) = buffer {
                    let into = CropOutput::from_buffer(b.clone(), 1, h, w)?;
                    let t = g.output(name).ok_or_else(|| Error::Gpu(format!("graph has no {name} output")))?;
                    crops.push(img_ops::crop(gpu, Chans::channel(t, channel)?, crop_from(c.fit, w, is_disparity), &into)?);
                }
            }
            self.submit(g, &upload, &crops)
        })
    }

    /// Disparity (and occlusion) of a rectified stereo pair of equal size. Blocks (native
    /// targets; in a browser use [`Engine::infer_async`]).
    pub fn infer(&self, left: &RgbImage, right: &RgbImage, opts: &InferOptions) -> Result<Output> {
        pollster::block_on(self.infer_async(left, right, opts))
    }

    /// [`Engine::infer`] without blocking: the results are read back through the event loop
    /// in a browser (on native targets the future is ready when first polled).
    pub async fn infer_async(&self, left: &RgbImage, right: &RgbImage, opts: &InferOptions) -> Result<Output> {
        if self.auto_scale {
            return self.infer_auto(left, right, opts).await;
        }
        Ok(self.infer_at(left, right, opts, self.scale, false).await?.0)
    }

    /// The graph options `infer` runs with for `opts` (what to pass to [`Engine::with_graph`]
    /// to build that graph ahead of a run).
    pub fn graph_options_for(&self, opts: &InferOptions) -> GraphOptions {
        GraphOptions { all_heads: opts.all_heads, confidence: opts.confidence, ..self.graph_options() }
    }

    /// [`Engine::infer`] at `scale`, with d3 (both views, at the input size) too when `d3`.
    async fn infer_at(&self, left: &RgbImage, right: &RgbImage, opts: &InferOptions, scale: f32, want_d3: bool) -> Result<(Output, Option<Vec<f32>>)> {
        self.answer(left, right, opts, scale, want_d3, None).await
    }

    /// [`Engine::infer_at`]; `after`: the d3 a [`Part::ToD3`] run of the pair at this scale
    /// read back and that run's number, so that only the refinement and the readout run (the
    /// whole network again if another run used the graph since).
    async fn answer(&self, left: &RgbImage, right: &RgbImage, opts: &InferOptions, scale: f32, want_d3: bool, after: Option<(Vec<f32>, u64)>) -> Result<(Output, Option<Vec<f32>>)> {
        let (h, w) = check_pair(left, right)?;
        let refine = self.net.config.refinement;
        let gopts = self.graph_options_for(opts);
        // the answer: post-processed, refined, or channel 0 of d3
        let answer = match (self.post.any(), refine) {
            (true, _) => Readout::PostProcessed,
            (false, true) => Readout::Graph(GraphOutput::DispRefined),
            (false, false) => Readout::Graph(GraphOutput::Disp3),
        };
        let d3 = Readout::Graph(GraphOutput::Disp3);
        let mut wanted: Vec<Readout> = vec![answer];
        if refine {
            wanted.push(Readout::Graph(GraphOutput::Occlusion));
        }
        if after.is_none() && (opts.right_disparity || want_d3) {
            wanted.push(d3);
        }
        if opts.all_heads {
            wanted.extend([GraphOutput::Disp1, GraphOutput::Disp2, GraphOutput::Disp3].map(Readout::Graph));
        }
        if opts.confidence {
            wanted.push(Readout::Graph(GraphOutput::Confidence));
        }
        wanted.sort_unstable();
        wanted.dedup();
        // the run and the copies of its results, under the graph's lock; then the reads
        let staged = self.with_cached(h, w, gopts, scale, |c| {
            match &after {
                Some((_, id)) if c.last_run.load(std::sync::atomic::Ordering::Relaxed) == *id => {
                    self.run_part(c, None, &wanted, Part::Refinement)?
                }
                _ => self.run(c, left, right, &wanted)?,
            };
            wanted.iter().map(|&name| Ok((name, c.crops[&name].0.stage(&self.gpu)?))).collect::<Result<Vec<_>>>()
        })?;
        let mut got = BTreeMap::new();
        for (name, s) in staged {
            got.insert(name, s.read_async(&self.gpu).await?);
        }
        let mut read = |name: Readout| got.remove(&name).ok_or_else(|| Error::Gpu(format!("{name:?} was not read back")));
        let plane = (h * w) as usize;
        let d3 = match after {
            Some((known, _)) => Some(known),
            None if wanted.contains(&d3) => Some(read(d3)?),
            None => None,
        };
        let mut out = Output { width: w, height: h, scale, ..Default::default() };
        out.disparity = match (answer, &d3) {
            (Readout::Graph(GraphOutput::Disp3), Some(d3)) => d3[..plane].to_vec(),
            (name, _) => read(name)?,
        };
        if refine {
            out.occlusion = Some(read(Readout::Graph(GraphOutput::Occlusion))?);
        }
        if let (true, Some(d3)) = (opts.right_disparity, &d3) {
            out.disparity_right = Some(d3[plane..].to_vec());
        }
        if let (true, Some(d3)) = (opts.all_heads, &d3) {
            for k in [GraphOutput::Disp1, GraphOutput::Disp2] {
                out.heads.insert(k, read(Readout::Graph(k))?);
            }
            out.heads.insert(GraphOutput::Disp3, d3.clone());
        }
        if opts.confidence {
            out.confidence = Some(read(Readout::Graph(GraphOutput::Confidence))?[..plane].to_vec());
        }
        Ok((out, d3.filter(|_| want_d3)))
    }
}
