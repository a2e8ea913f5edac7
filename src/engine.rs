//! The library's front door: an [`Engine`] holds a device, the folded weights on it and the
//! recorded graph of the last input size; [`Engine::infer`] takes two RGB images of any
//! (equal) size and returns disparity, occlusion and, with a focal length and baseline, depth.
//!
//! ```no_run
//! use drnet_wgpu::{Engine, Gpu, GpuOptions, InferOptions, RgbImage};
//! let gpu = std::sync::Arc::new(Gpu::new(&GpuOptions::default())?);
//! let engine = Engine::from_file(gpu, "weights/drnet-default.safetensors".as_ref())?;
//! let left = RgbImage::open("left.png".as_ref())?;
//! let right = RgbImage::open("right.png".as_ref())?;
//! let out = engine.infer(&left, &right, &InferOptions::default())?;
//! let depth = out.depth(700.0, 0.12); // metres, from focal (px) and baseline (m)
//! # Ok::<(), drnet_wgpu::Error>(())
//! ```

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use crate::device::Gpu;
use crate::error::{Error, Result};
use crate::model::gpu::{GpuGraph, GpuWeights};
use crate::model::{self, graph, Config, GraphOptions, Network, WeightFile};
use crate::tensor::Shape;

/// An RGB image, f32 in [0, 1], interleaved rows (H x W x 3).
#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl RgbImage {
    pub fn new(width: u32, height: u32, data: Vec<f32>) -> Result<RgbImage> {
        if width == 0 || height == 0 {
            return Err(Error::InvalidArgument(format!("empty image ({width}x{height})")));
        }
        if data.len() != (width * height * 3) as usize {
            return Err(Error::InvalidArgument(format!(
                "{} values for a {width}x{height} RGB image ({} expected)", data.len(), width * height * 3)));
        }
        Ok(RgbImage { width, height, data })
    }

    /// From 8-bit RGB bytes.
    pub fn from_rgb8(width: u32, height: u32, bytes: &[u8]) -> Result<RgbImage> {
        RgbImage::new(width, height, bytes.iter().map(|b| *b as f32 / 255.0).collect())
    }

    /// From any `image` crate image (8/16-bit, grey or colour; alpha dropped).
    pub fn from_dynamic(img: &image::DynamicImage) -> Result<RgbImage> {
        let rgb = img.to_rgb32f();
        RgbImage::new(rgb.width(), rgb.height(), rgb.into_raw())
    }

    /// Reads a PNG or JPEG file.
    pub fn open(path: &Path) -> Result<RgbImage> {
        let img = image::open(path).map_err(|e| Error::Image { path: path.to_path_buf(), message: e.to_string() })?;
        RgbImage::from_dynamic(&img)
    }
}

/// What to compute and read back beyond the left disparity (and occlusion).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InferOptions {
    /// Also return the right view's disparity (from d3).
    pub right_disparity: bool,
    /// Also run heads 1 and 2 and return d1, d2, d3 (both views) in `Output::heads`.
    pub all_heads: bool,
}

/// Results at the input size, row-major H x W.
#[derive(Clone, Debug, Default)]
pub struct Output {
    pub width: u32,
    pub height: u32,
    /// Left-view disparity in pixels (refined when the model has refinement, else d3).
    pub disparity: Vec<f32>,
    /// Occlusion probability (models with refinement).
    pub occlusion: Option<Vec<f32>>,
    /// Right-view disparity (d3, channel 1), when asked for.
    pub disparity_right: Option<Vec<f32>>,
    /// "disp1", "disp2", "disp3" (2 x H x W: left, right view), when asked for.
    pub heads: BTreeMap<String, Vec<f32>>,
}

impl Output {
    /// Depth `f * B / d` in the unit of `baseline`, 0 where the disparity is not positive.
    pub fn depth(&self, focal_px: f32, baseline: f32) -> Vec<f32> {
        self.disparity.iter().map(|&d| if d > 0.0 { focal_px * baseline / d } else { 0.0 }).collect()
    }
}

/// The size of a stereo pair, or why it is not one.
fn check_pair(left: &RgbImage, right: &RgbImage) -> Result<(u32, u32)> {
    if (left.width, left.height) != (right.width, right.height) {
        return Err(Error::InvalidArgument(format!(
            "left image is {}x{}, right image is {}x{}: a stereo pair must have equal sizes",
            left.width, left.height, right.width, right.height)));
    }
    if left.width == 0 || left.height == 0 {
        return Err(Error::InvalidArgument("empty image".into()));
    }
    Ok((left.height, left.width))
}

struct Cached {
    key: (u32, u32, GraphOptions),
    graph: GpuGraph,
}

/// StereoDRNet on one device.
pub struct Engine {
    gpu: Arc<Gpu>,
    net: Network,
    weights: GpuWeights,
    cache: Mutex<Option<Cached>>,
    pub metadata: BTreeMap<String, String>,
}

impl Engine {
    /// Loads a weight file (see `weights-tools/export.py`) onto `gpu`.
    pub fn from_file(gpu: Arc<Gpu>, path: &Path) -> Result<Engine> {
        Engine::new(gpu, &WeightFile::open(path)?)
    }

    pub fn from_bytes(gpu: Arc<Gpu>, bytes: &[u8]) -> Result<Engine> {
        Engine::new(gpu, &WeightFile::from_bytes(bytes)?)
    }

    pub fn new(gpu: Arc<Gpu>, file: &WeightFile) -> Result<Engine> {
        let net = Network::load(file)?;
        let weights = GpuWeights::new(&gpu, &net)?;
        Ok(Engine { gpu, net, weights, cache: Mutex::new(None), metadata: file.metadata.clone() })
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

    /// Runs `f` on the recorded graph for a padded `hp x wp` input, building it (and
    /// planning its memory) only when the size or options change.
    pub fn with_graph<T>(&self, hp: u32, wp: u32, opts: GraphOptions, f: impl FnOnce(&GpuGraph) -> Result<T>) -> Result<T> {
        let mut cache = self.cache.lock().unwrap();
        let key = (hp, wp, opts);
        if cache.as_ref().is_none_or(|c| c.key != key) {
            // free the old graph's textures before allocating the new ones
            *cache = None;
            let g = graph::build(&self.net, hp, wp, opts)?;
            *cache = Some(Cached { key, graph: GpuGraph::new(&self.gpu, &self.weights, g)? });
        }
        f(&cache.as_ref().unwrap().graph)
    }

    /// Runs the graph with every head and the intermediates kept, and reads back `names`
    /// (graph outputs, at the padded size, uncropped): for parity tests and debugging.
    pub fn trace(&self, left: &RgbImage, right: &RgbImage, names: &[&str]) -> Result<BTreeMap<String, (Shape, Vec<f32>)>> {
        let (h, w) = check_pair(left, right)?;
        let (hp, wp) = self.net.config.padded(h, w);
        let gpu = &self.gpu;
        self.with_graph(hp, wp, GraphOptions { all_heads: true, intermediates: true }, |g| {
            self.run(g, left, right)?;
            let mut out = BTreeMap::new();
            for name in names {
                let t = g.output(name).ok_or_else(|| Error::InvalidArgument(format!("the graph has no output '{name}'")))?;
                out.insert(name.to_string(), (t.shape, t.read(gpu)?));
            }
            Ok(out)
        })
    }

    /// Uploads the pair into the graph's inputs and submits one run.
    fn run(&self, g: &GpuGraph, left: &RgbImage, right: &RgbImage) -> Result<()> {
        let (h, w) = (left.height, left.width);
        let (tl, tr) = g.inputs();
        let (hp, wp) = (g.graph.height, g.graph.width);
        tl.write(&self.gpu, &model::prepare_image(&left.data, h, w, hp, wp))?;
        tr.write(&self.gpu, &model::prepare_image(&right.data, h, w, hp, wp))?;
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        g.encode(&mut enc, None);
        self.gpu.queue.submit([enc.finish()]);
        Ok(())
    }

    /// Disparity (and occlusion) of a rectified stereo pair of equal size.
    pub fn infer(&self, left: &RgbImage, right: &RgbImage, opts: &InferOptions) -> Result<Output> {
        let (h, w) = check_pair(left, right)?;
        let (hp, wp) = self.net.config.padded(h, w);
        let gopts = GraphOptions { all_heads: opts.all_heads, intermediates: false };
        let gpu = &self.gpu;
        self.with_graph(hp, wp, gopts, |g| {
            self.run(g, left, right)?;
            let read = |name: &str| -> Result<Vec<f32>> {
                let t = g.output(name).ok_or_else(|| Error::Gpu(format!("graph has no output '{name}'")))?;
                Ok(model::crop(&t.read(gpu)?, t.shape.c, hp, wp, h, w))
            };
            let mut out = Output { width: w, height: h, ..Default::default() };
            let d3 = if opts.right_disparity || !self.net.config.refinement { Some(read("disp3")?) } else { None };
            let plane = (h * w) as usize;
            if self.net.config.refinement {
                out.disparity = read("disp_refined")?;
                out.occlusion = Some(read("occlusion")?);
            } else {
                out.disparity = d3.as_ref().unwrap()[..plane].to_vec();
            }
            if opts.right_disparity {
                out.disparity_right = Some(d3.as_ref().unwrap()[plane..].to_vec());
            }
            if opts.all_heads {
                for k in ["disp1", "disp2", "disp3"] {
                    out.heads.insert(k.to_string(), read(k)?);
                }
            }
            Ok(out)
        })
    }
}
