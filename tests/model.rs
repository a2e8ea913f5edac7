//! The whole network against PyTorch's golden tensors (tests/data, made by
//! weights-tools/golden.py), and the GPU graph against the CPU-reference graph.

mod common;
use common::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use drnet_wgpu::ops::conv::Winograd;
use drnet_wgpu::model::{GraphOutput, Network, WeightFile};
use drnet_wgpu::{Engine, InferOptions, Regression, RgbImage, Shape};

struct Golden {
    tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
}

fn golden(case: &str) -> Golden {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(format!("{case}.golden.safetensors"));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors = BTreeMap::new();
    for (name, v) in st.tensors() {
        assert_eq!(v.dtype(), safetensors::Dtype::F32, "{name}");
        let data = v.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        tensors.insert(name, (v.shape().to_vec(), data));
    }
    Golden { tensors }
}

impl Golden {
    fn get(&self, name: &str) -> &[f32] {
        &self.tensors.get(name).unwrap_or_else(|| panic!("golden has no '{name}'")).1
    }
    /// The (3, H, W) planar input as an interleaved RGB image.
    fn image(&self, name: &str) -> RgbImage {
        let (shape, data) = &self.tensors[name];
        let (h, w) = (shape[1], shape[2]);
        let mut rgb = vec![0.0; 3 * h * w];
        for c in 0..3 {
            for i in 0..h * w {
                rgb[i * 3 + c] = data[c * h * w + i];
            }
        }
        RgbImage::new(w, h, rgb).unwrap()
    }
}

fn weights_path(case: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(format!("{case}.weights.safetensors"))
}

/// Relative L2 bounds per output, against PyTorch in float64 (the weights are f16-exact).
const BOUNDS: &[(GraphOutput, f64)] = &[
    (GraphOutput::FeaturesLeft, 1e-5),
    (GraphOutput::FeaturesRight, 1e-5),
    (GraphOutput::CostVolume, 1e-5),
    (GraphOutput::Cost1, 1e-5),
    (GraphOutput::Cost2, 1e-5),
    (GraphOutput::Cost3, 1e-5),
    (GraphOutput::Disp1, 1e-4),
    (GraphOutput::Disp2, 1e-4),
    (GraphOutput::Disp3, 1e-4),
    (GraphOutput::DispRefined, 1e-4),
    (GraphOutput::Occlusion, 1e-4),
];

fn crop(x: &[f32], s: Shape, h: u32, w: u32) -> Vec<f32> {
    drnet_wgpu::reference::image::crop(x, s, h, w)
}

fn check_case(case: &str, refine: bool) {
    let g = golden(case);
    let engine = Engine::from_file(Arc::new(drnet_wgpu::Gpu::from_env().unwrap()), &weights_path(case)).unwrap();
    assert_eq!(engine.config().refinement, refine);
    let (left, right) = (g.image("left"), g.image("right"));
    let names: Vec<GraphOutput> = BOUNDS.iter().map(|b| b.0).filter(|n| refine || !matches!(*n, GraphOutput::DispRefined | GraphOutput::Occlusion)).collect();
    let got = engine.trace(&left, &right, &names).unwrap();
    for (name, bound) in BOUNDS {
        let Some((shape, data)) = got.get(name) else { continue };
        // full-resolution outputs are compared at the input size (the golden is cropped)
        let full = name.name().starts_with("disp") || *name == GraphOutput::Occlusion;
        let data = if full { crop(data, *shape, left.height as u32, left.width as u32) } else { data.clone() };
        let e = rel_l2(&data, g.get(name.name()));
        eprintln!("{case} {name}: relative L2 {e:.2e}");
        assert!(e < *bound, "{case} {name}: relative L2 {e:.3e} >= {bound:.0e}");
    }
    // the public API gives the same final disparity
    let out = engine.infer(&left, &right, &Default::default()).unwrap();
    let want = if refine { g.get("disp_refined").to_vec() } else { g.get("disp3")[..(left.width * left.height)].to_vec() };
    assert_close(&format!("{case} infer"), &out.disparity, &want, 1e-4);
    if refine {
        assert_close(&format!("{case} occlusion"), out.occlusion.as_ref().unwrap(), g.get("occlusion"), 1e-4);
    }
    // every head and the right view through the public API
    let all = engine.infer(&left, &right, &InferOptions { all_heads: true, right_disparity: true, confidence: true }).unwrap();
    for k in [GraphOutput::Disp1, GraphOutput::Disp2, GraphOutput::Disp3] {
        assert_close(&format!("{case} infer {k}"), &all.heads[&k], g.get(k.name()), 1e-4);
    }
    let plane = left.width * left.height;
    assert_close(&format!("{case} right disparity"), all.disparity_right.as_ref().unwrap(), &g.get("disp3")[plane..], 1e-4);
    assert_eq!(all.disparity, out.disparity);
    // the confidence through the public API: the graph's (checked against the CPU graph in
    // gpu_graph_equals_cpu_graph), left view, at the input size
    let conf = all.confidence.as_ref().unwrap();
    let (shape, traced) = &engine.trace(&left, &right, &[GraphOutput::Confidence]).unwrap()[&GraphOutput::Confidence];
    assert_close(&format!("{case} confidence"), conf, &crop(traced, *shape, left.height as u32, left.width as u32)[..plane], 1e-6);
    assert!(out.confidence.is_none(), "confidence read back without being asked for");
}

#[test]
fn golden_with_refinement() {
    check_case("tiny_refine", true);
}

#[test]
fn golden_without_refinement() {
    check_case("tiny_norefine", false);
}

/// The GPU graph against the CPU-reference graph built with `regression`, output by output;
/// returns the CPU graph's refined disparity (padded size) and the engine.
fn golden_gpu_vs_cpu_graph(regression: Regression) -> (Vec<f32>, Engine) {
    let case = "tiny_refine";
    let g = golden(case);
    let file = WeightFile::open(&weights_path(case)).unwrap();
    let (left, right) = (g.image("left"), g.image("right"));
    let check = gpu_vs_cpu_graph(&file, &left, &right, regression, Winograd::Default);
    let refined = check.cpu.output(&check.graph, GraphOutput::DispRefined).unwrap();
    if regression == Regression::SoftArgmax {
        // CPU graph vs PyTorch
        let (h, w) = (left.height as u32, left.width as u32);
        let (hp, wp) = check.engine.config().padded(h, w);
        let e = rel_l2(&crop(refined, Shape::map(1, hp, wp), h, w), g.get("disp_refined"));
        assert!(e < 1e-4, "CPU graph vs PyTorch: {e:.3e}");
    }
    for &(name, e) in &check.errors {
        eprintln!("GPU vs CPU graph ({regression}), {name}: relative L2 {e:.3e}");
        assert!(e < 1e-5, "GPU vs CPU graph ({regression}), {name}: relative L2 {e:.3e}");
    }
    (refined.to_vec(), check.engine)
}

/// The GPU graph equals the CPU-reference graph, output by output.
#[test]
fn gpu_graph_equals_cpu_graph() {
    golden_gpu_vs_cpu_graph(Regression::SoftArgmax);
}

/// With the mode-window regression too; `infer` runs that graph, and the window changes the
/// answer (the golden case's softmax is not peaked enough for the window to be a no-op).
#[test]
fn mode_window_gpu_graph_equals_cpu_graph() {
    let how = Regression::ModeWindow { radius: 4 };
    let (soft, _) = golden_gpu_vs_cpu_graph(Regression::SoftArgmax);
    let (window, engine) = golden_gpu_vs_cpu_graph(how);
    assert_eq!(engine.regression(), how);
    let e = rel_l2(&window, &soft);
    assert!(e > 1e-3, "the mode window made no difference: {e:.3e}");
    let g = golden("tiny_refine");
    let (left, right) = (g.image("left"), g.image("right"));
    let (h, w) = (left.height as u32, left.width as u32);
    let (hp, wp) = engine.config().padded(h, w);
    let out = engine.infer(&left, &right, &InferOptions::default()).unwrap();
    let e = rel_l2(&out.disparity, &crop(&window, Shape::map(1, hp, wp), h, w));
    assert!(e < 1e-5, "infer vs CPU graph with the mode window: {e:.3e}");
}

/// The post-processing tests' case: tiny_refine's pair and weights, and the answer of an
/// engine without post-processing.
struct PostCase {
    left: RgbImage,
    right: RgbImage,
    h: u32,
    w: u32,
    file: WeightFile,
    gpu: Arc<drnet_wgpu::Gpu>,
    plain: drnet_wgpu::Output,
}

fn post_case() -> PostCase {
    let g = golden("tiny_refine");
    let (left, right) = (g.image("left"), g.image("right"));
    let (h, w) = (left.height as u32, left.width as u32);
    let file = WeightFile::open(&weights_path("tiny_refine")).unwrap();
    let gpu = Arc::new(drnet_wgpu::Gpu::from_env().unwrap());
    let plain = Engine::new(gpu.clone(), &file).unwrap().infer(&left, &right, &InferOptions::default()).unwrap();
    PostCase { left, right, h, w, file, gpu, plain }
}

/// `infer` with the median filter returns the CPU reference filter of the unfiltered answer
/// (guided by the left image), and the filter changes that answer.
#[test]
fn median_filter_in_infer() {
    use drnet_wgpu::ops::median::{MedianFilter, BRACKET};
    let PostCase { left, right, h, w, file, gpu, plain } = post_case();
    let f = MedianFilter::new(4).unwrap();
    let engine = Engine::new(gpu, &file).unwrap().with_median(Some(f));
    let out = engine.infer(&left, &right, &InferOptions::default()).unwrap();
    let want = drnet_wgpu::reference::median::weighted_median(&plain.disparity, &left.data, h, w, f);
    let off = out.disparity.iter().zip(&want).filter(|(a, b)| (*a - *b).is_nan() || (*a - *b).abs() > BRACKET).count();
    assert!(off * 200 <= want.len(), "infer with {f}: {off} of {} pixels differ from the reference", want.len());
    let moved = want.iter().zip(&plain.disparity).filter(|(a, b)| (*a - *b).abs() > 1e-6).count();
    assert!(moved * 10 > want.len(), "the filter hardly changed the answer ({moved} pixels)");
    assert_eq!(out.occlusion, plain.occlusion, "the filter touches the disparity only");
}

#[test]
fn subpixel_refinement_in_infer() {
    // alone, and followed by the median filter: equal to the references applied in turn to
    // the unrefined answer
    use drnet_wgpu::ops::median::{MedianFilter, BRACKET};
    use drnet_wgpu::reference::{median::weighted_median, subpixel::refine};
    let PostCase { left, right, h, w, file, gpu, plain } = post_case();
    let refined = refine(&plain.disparity, &left.data, &right.data, h, w);
    let moved = refined.iter().zip(&plain.disparity).filter(|(a, b)| (*a - *b).abs() > 1e-4).count();
    assert!(moved * 20 > refined.len(), "the refinement hardly changed the answer ({moved} pixels)");
    let f = MedianFilter::new(4).unwrap();
    for (median, want) in [(None, refined.clone()), (Some(f), weighted_median(&refined, &left.data, h, w, f))] {
        let engine = Engine::new(gpu.clone(), &file).unwrap().with_subpixel(true).with_median(median);
        let out = engine.infer(&left, &right, &InferOptions::default()).unwrap();
        let off = out.disparity.iter().zip(&want).filter(|(a, b)| (*a - *b).is_nan() || (*a - *b).abs() > 1e-3 + BRACKET).count();
        assert!(off * 200 <= want.len(), "infer with refinement, {median:?}: {off} of {} pixels differ from the references", want.len());
        assert_eq!(out.occlusion, plain.occlusion, "the post-processing touches the disparity only");
    }
}

/// The network at a scale (enlarged and shrunk): `infer` equals resizing the pair on the
/// host (the reference resize), running the network at that size and resizing its outputs
/// back, disparities times w / w'; with the median filter too, which then runs at the
/// network's size. Every output written (no NaN), and the scale changes the answer.
#[test]
fn scale_in_infer() {
    use drnet_wgpu::engine::network_size;
    use drnet_wgpu::ops::median::MedianFilter;
    use drnet_wgpu::reference::image::resize;
    let PostCase { left, right, h, w, file, gpu, plain } = post_case();
    let f = MedianFilter::new(3).unwrap();
    for (scale, median) in [(1.5f32, None), (0.6, None), (1.3, Some(f))] {
        let (fh, fw) = network_size(h, w, scale);
        assert!((fh, fw) != (h, w));
        let small = |im: &drnet_wgpu::io::RgbImage| drnet_wgpu::io::RgbImage::new(fw as usize, fh as usize, resize(&im.data, 3, h, w, fh, fw)).unwrap();
        let at_fit = Engine::new(gpu.clone(), &file).unwrap().with_median(median).infer(&small(&left), &small(&right), &InferOptions::default()).unwrap();
        let back = |x: &[f32], gain: f32| -> Vec<f32> { resize(x, 1, fh, fw, h, w).into_iter().map(|v| v * gain).collect() };
        let engine = Engine::new(gpu.clone(), &file).unwrap().with_scale(scale).unwrap().with_median(median);
        let out = engine.infer(&left, &right, &InferOptions::default()).unwrap();
        assert!(out.disparity.iter().chain(out.occlusion.as_ref().unwrap()).all(|v| v.is_finite()), "scale {scale}: unwritten output");
        let what = format!("scale {scale} ({fh}x{fw}), median {median:?}");
        assert_close(&format!("{what}: disparity"), &out.disparity, &back(&at_fit.disparity, w as f32 / fw as f32), 1e-4);
        assert_close(&format!("{what}: occlusion"), out.occlusion.as_ref().unwrap(), &back(at_fit.occlusion.as_ref().unwrap(), 1.0), 1e-4);
        assert!(rel_l2(&out.disparity, &plain.disparity) > 1e-3, "{what}: the same answer as without the scale");
    }
    assert!(Engine::new(gpu.clone(), &file).unwrap().with_scale(0.1).is_err());
    assert!(Engine::new(gpu, &file).unwrap().with_scale(f32::NAN).is_err());
}

/// The automatic scale's criterion on a row worked by hand: matches inside the image count,
/// the right disparity is sampled linearly, a match outside is left out.
#[test]
fn lr_consistency_by_hand() {
    use drnet_wgpu::engine::lr_consistency;
    let (left, right) = ([0.0, 1.0, 1.5, 10.0], [2.0, 4.0, 6.0, 8.0]);
    // |0 - 2|, |1 - 2|, |1.5 - (2 + 4) / 2|; x = 3 matches at -7
    assert_eq!(lr_consistency(&left, &right, 4), 1.5);
    assert_eq!(lr_consistency(&[5.0, 5.0], &[1.0, 1.0], 2), f32::INFINITY);
}

/// `infer` with the automatic scale: the first trial is the engine's scale; a second (1.5
/// times it) runs exactly when 1.5 times the 99.5 % quantile of the first answer leaves
/// AUTO_MARGIN px under maxdisp; each trial's figure is the left-right inconsistency of the
/// d3 a fixed-scale engine gives at that scale; the answer is that engine's answer at the
/// trial with the smallest figure, every pixel written. Two cases, one for each side of the
/// range check: tiny_refine's random weights (answers across its whole range) and the
/// default weights on the bundled sample pair at half size (disparities under 30 px).
#[test]
fn auto_scale_in_infer() {
    use drnet_wgpu::engine::{lr_consistency, AUTO_MARGIN, AUTO_SCALES};
    use drnet_wgpu::reference::image::resize;
    let PostCase { left, right, file, gpu, .. } = post_case();
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let half = |name: &str| {
        let im = drnet_wgpu::io::load_rgb(repo.join("samples").join(name)).unwrap();
        let (h, w) = (im.height as u32, im.width as u32);
        RgbImage::new((w / 2) as usize, (h / 2) as usize, resize(&im.data, 3, h, w, h / 2, w / 2)).unwrap()
    };
    let default = WeightFile::open(&repo.join("weights/drnet-default.safetensors")).unwrap();
    let mut branches = Vec::new();
    let mut kept = Vec::new();
    for (file, left, right) in [(&file, left, right), (&default, half("left.png"), half("right.png"))] {
        let (h, w) = (left.height as u32, left.width as u32);
        let plane = (h * w) as usize;
        let engine = || Engine::new(gpu.clone(), file).unwrap();
        let maxdisp = engine().config().maxdisp as f32;
        let out = engine().with_auto_scale(true).infer(&left, &right, &InferOptions::default()).unwrap();
        assert!(out.disparity.iter().chain(out.occlusion.as_ref().unwrap()).all(|v| v.is_finite()), "unwritten output");
        let fixed = |s: f32| engine().with_scale(s).unwrap().infer(&left, &right, &InferOptions { all_heads: true, ..Default::default() }).unwrap();
        let first = fixed(1.0);
        let mut sorted = first.disparity.clone();
        sorted.sort_by(f32::total_cmp);
        let q = sorted[(0.995 * (plane - 1) as f64).floor() as usize];
        let runs_second = AUTO_SCALES[1] * q <= maxdisp - AUTO_MARGIN;
        let want: Vec<f32> = if runs_second { AUTO_SCALES.to_vec() } else { vec![1.0] };
        assert_eq!(out.scale_trials.iter().map(|t| t.0).collect::<Vec<_>>(), want, "trials (quantile {q}, maxdisp {maxdisp})");
        branches.push(runs_second);
        let second = runs_second.then(|| fixed(AUTO_SCALES[1]));
        let at = |s: f32| if s == 1.0 { &first } else { second.as_ref().unwrap() };
        let mut best = (f32::INFINITY, 0.0);
        for &(s, lr) in &out.scale_trials {
            let d3 = &at(s).heads[&GraphOutput::Disp3];
            assert_eq!(lr, lr_consistency(&d3[..plane], &d3[plane..], w as usize), "trial {s}");
            if lr < best.0 {
                best = (lr, s);
            }
        }
        assert_eq!(out.scale, best.1);
        kept.push(out.scale);
        let chosen = at(best.1);
        assert_eq!(out.disparity, chosen.disparity, "the answer of the scale kept");
        assert_eq!(out.occlusion, chosen.occlusion);
    }
    assert_eq!(branches, [false, true], "each side of the range check ran once");
    // the second case keeps 1.5: its answer came from the refinement run after the candidate's
    // run to d3 (Engine::infer runs a later candidate without the refinement first), and equals
    // the fixed-scale run's
    assert_eq!(kept, [1.0, 1.5], "which scale each case kept");
}

/// On a device whose largest allocation is under one tensor of row 37's maps (what a 4K pair
/// meets on lavapipe), the memory plan gives the fused rows 36-37 two map tensors, and the
/// network's answer is the one of a device without the limit (one map tensor; the GPU graph
/// is checked against the CPU graph above). The default weights (maxdisp 96) on a 128x128
/// pair: there the maps (40 x 32 channels at 32x32) are the largest tensor.
#[test]
fn row37_maps_in_two_tensors_on_a_small_allocation_limit() {
    use drnet_wgpu::gpu::{AdapterChoice, GpuOptions};
    let file = WeightFile::open(&Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/drnet-default.safetensors")).unwrap();
    let net = Network::load(&file).unwrap();
    let (h, w) = (128u32, 128u32);
    let (hp, wp) = net.config.padded(h, w);
    let mut r = rng(37);
    let img = |r: &mut _| RgbImage::new(w as usize, h as usize, uniform(r, (3 * h * w) as usize).into_iter().map(|v| 0.5 + 0.4 * v).collect()).unwrap();
    let (left, right) = (img(&mut r), img(&mut r));
    let maps_one = Shape::map(40 * 32, hp / 4, wp / 4).bytes();
    let gpu = drnet_wgpu::Gpu::new(&GpuOptions {
        adapter: AdapterChoice::from_env(),
        max_buffer_size: Some(maps_one - 1),
        max_storage_buffer_binding_size: Some(maps_one - 1),
        ..Default::default()
    })
    .unwrap();
    assert!(gpu.memory().max_allocation < maps_one);
    let engine = Engine::new(Arc::new(gpu), &file).unwrap();
    let got = engine.infer(&left, &right, &InferOptions::default()).unwrap();
    // (the limit also shrinks the Winograd slabs, so some layers run direct: equal to rounding)
    let want = Engine::new(Arc::new(drnet_wgpu::Gpu::from_env().unwrap()), &file).unwrap().infer(&left, &right, &InferOptions::default()).unwrap();
    assert_close("refined disparity, row 37's maps in two tensors", &got.disparity, &want.disparity, 1e-5);
}

/// The golden cases are small networks with random weights. The shipped weights are the
/// paper's full depth (3 + 15 + 6 feature blocks, every Winograd variant the engine picks for
/// them): on a crop of the sample pair, the GPU graph equals the CPU-reference graph to the
/// same bound, output by output.
#[test]
fn default_weights_gpu_graph_equals_cpu_graph() {
    for (name, e) in shipped_weights_gpu_vs_cpu_graph(Winograd::Default) {
        assert!(e < 1e-5, "default weights, GPU vs CPU graph, {name}: relative L2 {e:.3e}");
    }
}

/// `Engine::with_winograd(Winograd::F4)` (F(4, 3) along every axis of every Winograd layer:
/// faster, and over the bounds the random-weight golden networks are held to above) on the
/// shipped weights: their outputs stay within the bound the default is held to.
#[test]
fn default_weights_with_f4_everywhere_stay_within_the_bound() {
    for (name, e) in shipped_weights_gpu_vs_cpu_graph(Winograd::F4) {
        assert!(e < 1e-5, "Winograd::F4, shipped weights, GPU vs CPU graph, {name}: relative L2 {e:.3e}");
    }
}
