//! Shared test helpers: one device for the whole test binary, seeded data, error norms.
#![allow(dead_code)]

use std::sync::OnceLock;

pub mod cli;
pub mod fusion;

use drnet_wgpu::{Gpu, Shape, Tensor};
use rand::{rngs::SmallRng, Rng, SeedableRng};

/// The device every test in a binary shares (`DRNET_ADAPTER` picks it; lavapipe in CI).
pub fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| match Gpu::from_env() {
        Ok(g) => g,
        Err(e) => panic!("tests need a wgpu adapter: {e}"),
    })
}

pub fn rng(seed: u64) -> SmallRng {
    SmallRng::seed_from_u64(seed)
}

/// `n` uniform values in [-1, 1).
pub fn uniform(rng: &mut SmallRng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.gen_range(-1.0f32..1.0)).collect()
}

/// ||a - b|| / ||b||; any NaN or infinity in `a` (an unwritten, poisoned element) fails.
pub fn rel_l2(got: &[f32], want: &[f32]) -> f64 {
    assert_eq!(got.len(), want.len(), "length mismatch");
    if let Some(i) = got.iter().position(|v| !v.is_finite()) {
        panic!("element {i} of {} is {} (unwritten or overflowed)", got.len(), got[i]);
    }
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (g, w) in got.iter().zip(want) {
        num += (*g as f64 - *w as f64).powi(2);
        den += (*w as f64).powi(2);
    }
    if den == 0.0 {
        num.sqrt()
    } else {
        (num / den).sqrt()
    }
}

pub fn assert_close(what: &str, got: &[f32], want: &[f32], tol: f64) {
    let e = rel_l2(got, want);
    assert!(e < tol, "{what}: relative L2 error {e:.3e} >= {tol:.1e}");
    assert!(want.iter().any(|v| *v != 0.0), "{what}: reference is all zeros, the test proves nothing");
}

/// A tensor filled with NaN, so unwritten outputs are caught.
pub fn poisoned(shape: Shape, label: &str) -> Tensor {
    let t = Tensor::new(gpu(), shape, label).unwrap();
    t.poison(gpu());
    t
}

pub fn upload(shape: Shape, data: &[f32], label: &str) -> Tensor {
    Tensor::from_data(gpu(), shape, data, label).unwrap()
}

/// A fresh folder under the system temp dir, removed when dropped.
pub struct TempDir(std::path::PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        use std::sync::atomic::{AtomicU32, Ordering};
        static N: AtomicU32 = AtomicU32::new(0);
        let p = std::env::temp_dir().join(format!("drnet-test-{tag}-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed)));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
    pub fn path(&self) -> &std::path::Path {
        &self.0
    }
    pub fn join(&self, n: &str) -> std::path::PathBuf {
        self.0.join(n)
    }
    /// The sorted names of the entries directly inside.
    pub fn names(&self) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(&self.0).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs the convolution `w` (packed from `cw`, direct or Winograd) on seeded data into a
/// NaN-poisoned output, and the CPU reference on the same data: the input (and, with
/// `with_residual`, a residual) drawn from `seed` ^ the input's size. Returns the output
/// tensor and the reference's values.
pub fn conv_vs_reference(
    s: Shape,
    cw: &drnet_wgpu::ops::conv::ConvWeights,
    spec: &drnet_wgpu::ops::conv::ConvSpec,
    w: &drnet_wgpu::ops::conv::GpuConvWeights,
    with_residual: bool,
    seed: u64,
) -> (Tensor, Vec<f32>) {
    let g = gpu();
    let mut r = rng(s.numel() as u64 ^ seed);
    let x = uniform(&mut r, s.numel());
    let so = spec.out_shape(s, cw.cout, cw.k).unwrap();
    let res = with_residual.then(|| uniform(&mut r, so.numel()));
    let (want, _) = drnet_wgpu::reference::conv::conv(&x, s, cw, spec, res.as_deref());
    let input = upload(s, &x, "x");
    let out = poisoned(so, "y");
    let rt = res.as_ref().map(|d| upload(so, d, "res"));
    let op = drnet_wgpu::ops::conv::conv(g, (&input).into(), (&out).into(), w, spec, rt.as_ref().map(|t| t.into()), None).unwrap();
    drnet_wgpu::gpu::run(g, &[&op]).unwrap();
    (out, want)
}

/// Seeded convolution weights of `cout` x `cin` x `k`, scaled by 1 / sqrt(fan-in), with an
/// optional seeded bias.
pub fn conv_weights(seed: u64, cout: u32, cin: u32, k: [u32; 3], bias: bool) -> drnet_wgpu::ops::conv::ConvWeights {
    let mut r = rng(seed);
    let n = (cout * cin * k.iter().product::<u32>()) as usize;
    let scale = 1.0 / ((cin * k.iter().product::<u32>()) as f32).sqrt();
    drnet_wgpu::ops::conv::ConvWeights {
        cout,
        cin,
        k,
        weight: uniform(&mut r, n).into_iter().map(|v| v * scale).collect(),
        bias: bias.then(|| uniform(&mut r, cout as usize)),
    }
}

/// The GPU graph of `file` against its CPU-reference graph (f64 accumulation), both built with
/// `regression` and every output, on a pair (padded as the engine pads it).
pub struct GraphCheck {
    pub graph: drnet_wgpu::model::Graph,
    pub cpu: drnet_wgpu::model::cpu::CpuRun,
    pub engine: drnet_wgpu::Engine,
    /// The relative L2 error of each output, GPU against CPU (unwritten outputs caught).
    pub errors: Vec<(drnet_wgpu::model::GraphOutput, f64)>,
}

/// The engine runs its convolutions with the algorithms `policy` picks.
pub fn gpu_vs_cpu_graph(
    file: &drnet_wgpu::model::WeightFile,
    left: &drnet_wgpu::RgbImage,
    right: &drnet_wgpu::RgbImage,
    regression: drnet_wgpu::Regression,
    policy: drnet_wgpu::ops::conv::Winograd,
) -> GraphCheck {
    use drnet_wgpu::model::{cpu, graph, GraphOptions, GraphOutput, Network};
    use drnet_wgpu::ops::image::{IMAGENET_MEAN, IMAGENET_STD};
    use drnet_wgpu::reference::image::normalize_pad;
    let net = Network::load(file).unwrap();
    let (h, w) = (left.height as u32, left.width as u32);
    let (hp, wp) = net.config.padded(h, w);
    let graph = graph::build(&net.config, hp, wp, GraphOptions { all_heads: true, intermediates: true, confidence: true, regression }).unwrap();
    let l = normalize_pad(&left.data, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
    let r = normalize_pad(&right.data, h, w, hp, wp, IMAGENET_MEAN, IMAGENET_STD);
    let cpu = cpu::run(&net, &graph, &l, &r, |_, _| {}).unwrap();
    let engine = drnet_wgpu::Engine::new(std::sync::Arc::new(Gpu::from_env().unwrap()), file).unwrap().with_winograd(policy).unwrap().with_regression(regression);
    let names: Vec<GraphOutput> = graph.outputs.keys().copied().collect();
    let got = engine.trace(left, right, &names).unwrap();
    let errors = names
        .into_iter()
        .map(|name| {
            let (got, want) = (&got[&name].1, cpu.output(&graph, name).unwrap());
            assert!(got.iter().all(|v| v.is_finite()), "{name}: unwritten output");
            let e = rel_l2(got, want);
            eprintln!("GPU vs CPU graph ({regression}, convolutions {policy}) {name}: {e:.2e}");
            (name, e)
        })
        .collect();
    GraphCheck { graph, cpu, engine, errors }
}

/// [`gpu_vs_cpu_graph`] of the shipped weights (`weights/drnet-default.safetensors`, the
/// paper's full depth) on a 128x64 crop of the sample pair's middle, where both views see
/// texture, with the soft-argmax, convolutions as `policy` picks. About 20 s of CPU graph on a
/// 2-core machine.
pub fn shipped_weights_gpu_vs_cpu_graph(policy: drnet_wgpu::ops::conv::Winograd) -> Vec<(drnet_wgpu::model::GraphOutput, f64)> {
    use drnet_wgpu::model::WeightFile;
    use drnet_wgpu::RgbImage;
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let file = WeightFile::open(&repo.join("weights/drnet-default.safetensors")).unwrap();
    let (x0, y0, w, h) = (120usize, 90usize, 128usize, 64usize);
    let crop = |name: &str| {
        let im = drnet_wgpu::io::load_rgb(repo.join("samples").join(name)).unwrap();
        let mut rgb = Vec::with_capacity(3 * w * h);
        for y in y0..y0 + h {
            rgb.extend_from_slice(&im.data[3 * (y * im.width + x0)..3 * (y * im.width + x0 + w)]);
        }
        RgbImage::new(w, h, rgb).unwrap()
    };
    let check = gpu_vs_cpu_graph(&file, &crop("left.png"), &crop("right.png"), drnet_wgpu::Regression::SoftArgmax, policy);
    assert_eq!(check.engine.config().padded(h as u32, w as u32), (h as u32, w as u32), "the crop needs no padding");
    check.errors
}
