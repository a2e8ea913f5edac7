//! The `drnet-wgpu` binary end to end on small inputs: infer writes every output and they read
//! back with the right sizes and values, eval reproduces hand-computed metrics in every
//! dataset layout, bench runs and its JSON parses, and each error case gives one `error:`
//! line, its exit code and no panic.

mod common;
use common::cli::*;

use std::path::{Path, PathBuf};
use std::process::Command;

use drnet_wgpu::io;

#[test]
fn infer_writes_every_output_and_they_read_back() {
    let d = temp_dir("infer");
    let (l, r) = write_pair(&d, "scene.png", "scene_r.png", 1);
    let out = d.join("out");
    let weights = tiny_weights();
    let (focal, baseline) = (50.0f32, 0.2f32);
    let stdout = ok(&run(&[
        &"infer", &l, &r, &"--weights", &weights, &"--out", &out,
        &"--focal", &"50", &"--baseline", &"0.2",
    ]));
    assert!(stdout.contains("adapter:"), "{stdout}");
    assert!(stdout.contains("64x48"), "{stdout}");
    assert!(stdout.contains("maxdisp 32"), "{stdout}");
    assert!(stdout.contains("inference"), "{stdout}");
    for f in ["scene_disp.png", "scene_disp.pfm", "scene_disp_color.png", "scene_occ.png", "scene_conf.png", "scene_depth.png", "scene_depth.pfm", "scene.ply"] {
        assert!(out.join(f).is_file(), "{f} missing; stdout:\n{stdout}");
    }
    // no temporary files left behind
    for e in std::fs::read_dir(&out).unwrap() {
        let n = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!n.starts_with(io::TEMP_PREFIX), "temporary file {n} left");
    }
    let pfm = io::read_pfm_map(out.join("scene_disp.pfm")).unwrap();
    let png = io::read_kitti_disparity(out.join("scene_disp.png")).unwrap();
    assert_eq!((pfm.width, pfm.height), (W as usize, H as usize));
    assert_eq!((png.width, png.height), (W as usize, H as usize));
    let mut valid = 0;
    for (a, b) in pfm.data.iter().zip(&png.data) {
        assert!(a.is_finite() && *a >= 0.0 && *a < 64.0, "implausible disparity {a}");
        if *a > 0.0 {
            valid += 1;
            assert!((a - b).abs() <= 1.0 / 256.0, "PFM {a} vs PNG/256 {b}");
        } else {
            assert!(b.is_infinite(), "disparity 0 is stored as invalid (0) in the PNG");
        }
    }
    let (lo, hi) = pfm.valid_range().unwrap();
    assert!(hi > lo, "constant disparity map");
    assert!(stdout.contains(&format!("{lo:.2}")) && stdout.contains(&format!("{hi:.2}")), "colour range not printed:\n{stdout}");
    let color = image::open(out.join("scene_disp_color.png")).unwrap();
    assert_eq!((color.width(), color.height(), color.color()), (W, H, image::ColorType::Rgb8));
    let occ = image::open(out.join("scene_occ.png")).unwrap();
    assert_eq!((occ.width(), occ.height(), occ.color()), (W, H, image::ColorType::L8));
    // the confidence: 8-bit, not constant (the tiny network is sure of some pixels, not others)
    let conf = image::open(out.join("scene_conf.png")).unwrap().into_luma8();
    assert_eq!(conf.dimensions(), (W, H));
    let (cmin, cmax) = conf.as_raw().iter().fold((255u8, 0u8), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(cmax > cmin, "constant confidence map {cmin}");
    // depth = f * B / d, as PFM (m) and 16-bit PNG (mm)
    let depth = io::read_pfm_map(out.join("scene_depth.pfm")).unwrap();
    let depth_png = image::open(out.join("scene_depth.png")).unwrap().into_luma16();
    assert_eq!(depth_png.dimensions(), (W, H));
    for (i, d) in pfm.data.iter().enumerate() {
        if *d > 0.0 {
            let z = focal * baseline / d;
            assert!((depth.data[i] - z).abs() <= 1e-4 * z.max(1.0), "depth {} vs {z}", depth.data[i]);
            assert_eq!(depth_png.as_raw()[i], io::depth_mm_value(z));
        } else {
            assert_eq!(depth_png.as_raw()[i], 0);
        }
    }
    // binary PLY: one vertex per valid pixel, coloured
    let ply = std::fs::read(out.join("scene.ply")).unwrap();
    let head = text(&ply[..ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11]);
    assert!(head.contains(&format!("element vertex {valid}\n")), "{head}");
    assert!(head.contains("property uchar red"), "{head}");
    assert_eq!(ply.len(), head.len() + valid * (12 + 3));
}

#[test]
fn infer_many_pairs_from_folders_and_a_list() {
    let d = temp_dir("infer_many");
    write_pair(&d, "L/a.png", "R/a.png", 2);
    write_pair(&d, "L/b.png", "R/b.png", 3);
    let out = d.join("out");
    let weights = tiny_weights();
    let stdout = ok(&run(&[
        &"infer", &"--left-dir", &d.join("L"), &"--right-dir", &d.join("R"), &"--weights", &weights,
        &"--out", &out, &"--outputs", &"disp,color",
    ]));
    assert!(stdout.contains("2 pairs"), "{stdout}");
    let mut names: Vec<String> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names, ["a_disp.png", "a_disp_color.png", "b_disp.png", "b_disp_color.png"]);
    // a list file, paths relative to it
    std::fs::write(d.join("pairs.txt"), "# left right\nL/a.png R/a.png\nL/b.png R/b.png # second\n").unwrap();
    let out2 = d.join("out2");
    ok(&run(&[&"infer", &"--list", &d.join("pairs.txt"), &"--weights", &weights, &"--out", &out2, &"--outputs", &"pfm"]));
    let a1 = io::read_kitti_disparity(out.join("a_disp.png")).unwrap();
    let a2 = io::read_pfm_map(out2.join("L_a_disp.pfm")).unwrap();
    assert!(out2.join("L_b_disp.pfm").is_file());
    for (p, f) in a1.data.iter().zip(&a2.data) {
        if f.is_finite() && *f > 0.0 {
            assert!((p - f).abs() <= 1.0 / 256.0, "same pair, same result: {p} vs {f}");
        }
    }
    // the scale, the mode-window regression, the sub-pixel refinement and the median filter:
    // each said, and a different answer on the same pair
    let variants: [(&[&str], &str); 4] = [
        (&["--scale", "1.5"], "network at scale 1.5"),
        (&["--mode-window", "4"], "regression mode window +-4"),
        (&["--subpixel"], "sub-pixel refinement"),
        (&["--median", "5"], "weighted median r5"),
    ];
    for (i, (flags, said)) in variants.into_iter().enumerate() {
        let out_v = d.join(format!("out{}", i + 3));
        let pairs = d.join("pairs.txt");
        let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"infer", &"--list", &pairs, &"--weights", &weights, &"--out", &out_v, &"--outputs", &"pfm"];
        args.extend(flags.iter().map(|f| f as &dyn AsRef<std::ffi::OsStr>));
        let stdout = ok(&run(&args));
        assert!(stdout.contains(said), "{stdout}");
        let a_v = io::read_pfm_map(out_v.join("L_a_disp.pfm")).unwrap();
        assert!(a_v.data.iter().all(|v| v.is_finite()));
        let moved = a_v.data.iter().zip(&a2.data).filter(|(v, s)| (*v - *s).abs() > 1e-3).count();
        assert!(moved > 0, "{flags:?} changed nothing");
    }
    // a bad radius or scale is refused as usage
    fails(&run(&[&"infer", &"--list", &d.join("pairs.txt"), &"--weights", &weights, &"--out", &d.join("out9"), &"--median", &"0"]), 2, "--median");
    fails(&run(&[&"infer", &"--list", &d.join("pairs.txt"), &"--weights", &weights, &"--out", &d.join("out9"), &"--scale", &"9"]), 2, "--scale");
    fails(&run(&[&"infer", &"--list", &d.join("pairs.txt"), &"--weights", &weights, &"--out", &d.join("out9"), &"--scale", &"big"]), 2, "neither a number nor 'auto'");
    fails(&run(&[&"bench", &"--weights", &weights, &"--width", &"64", &"--height", &"32", &"--scale", &"auto"]), 2, "--scale auto is for infer and eval");
}

#[test]
fn info_lists_adapters_limits_and_the_weight_file() {
    let weights = tiny_weights();
    let stdout = ok(&run(&[&"info", &"--weights", &weights]));
    for want in [
        "adapters found", "chosen", "max_texture_dimension_3d", "max_buffer_size", "max_storage_buffer_binding_size",
        "max_uniform_buffer_binding_size", "max_compute_invocations_per_workgroup", "largest allocation", "shader f16", "subgroups",
        "timestamps", "maxdisp          32", "refinement       yes", "parameters", "size on disk", "f16",
    ] {
        assert!(stdout.contains(want), "'{want}' missing:\n{stdout}");
    }
}

/// The subcommands `drnet-wgpu --help` lists (its "Commands:" section, less `help`).
fn subcommands() -> Vec<String> {
    let stdout = ok(&run(&[&"--help"]));
    let section = stdout.split("Commands:").nth(1).unwrap_or_else(|| panic!("no Commands: section in --help:\n{stdout}"));
    section
        .lines()
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .filter(|c| c != "help")
        .collect()
}

#[test]
fn help_has_examples_for_every_subcommand() {
    let subs = subcommands();
    assert!(subs.len() >= 7 && subs.iter().any(|s| s == "reconstruct"), "subcommands read from --help: {subs:?}");
    let stdout = ok(&run(&[&"--help"]));
    assert!(stdout.contains("Examples:") && stdout.contains("Exit codes"), "{stdout}");
    for sub in &subs {
        // the top-level help shows each subcommand in use, and its own help has examples
        let shown = stdout.lines().any(|l| l.split_whitespace().take(2).eq(["drnet-wgpu", sub.as_str()]));
        assert!(shown, "--help has no example of {sub}:\n{stdout}");
        let own = ok(&run(&[sub as &dyn AsRef<std::ffi::OsStr>, &"--help"]));
        assert!(own.contains("Examples:"), "{sub} --help:\n{own}");
        assert!(own.contains(&format!("drnet-wgpu {sub}")), "{sub} --help:\n{own}");
    }
    let stdout = ok(&run(&[&"infer", &"--help"]));
    assert!(stdout.contains("maxdisp") && stdout.contains("fixed by the weight"), "{stdout}");
}

#[test]
fn errors_are_one_line_with_an_exit_code_and_no_panic() {
    let d = temp_dir("errors");
    let (l, r) = write_pair(&d, "l.png", "r.png", 4);
    let weights = tiny_weights();
    let out = d.join("out");
    // missing weight file
    let missing = d.join("nope.safetensors");
    fails(&run(&[&"infer", &l, &r, &"--weights", &missing, &"--out", &out]), 2, "nope.safetensors");
    // a weight file that is not one
    std::fs::write(d.join("junk.safetensors"), b"not a weight file").unwrap();
    fails(&run(&[&"infer", &l, &r, &"--weights", &d.join("junk.safetensors"), &"--out", &out]), 2, "junk.safetensors");
    // mismatched image sizes
    image::RgbImage::new(32, 48).save(d.join("small.png")).unwrap();
    fails(&run(&[&"infer", &l, &d.join("small.png"), &"--weights", &weights, &"--out", &out]), 2, "equal sizes");
    // unreadable image, missing image
    std::fs::write(d.join("garbage.png"), b"this is not a PNG").unwrap();
    fails(&run(&[&"infer", &l, &d.join("garbage.png"), &"--weights", &weights, &"--out", &out]), 2, "garbage.png");
    fails(&run(&[&"infer", &d.join("missing.png"), &r, &"--weights", &weights, &"--out", &out]), 2, "missing.png");
    // an output folder that cannot be created (below a regular file): before any work
    let blocked = d.join("l.png").join("sub");
    let o = run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &blocked]);
    fails(&o, 1, "output folder");
    assert!(!text(&o.stdout).contains("inference"), "the network ran before the output check");
    // depth outputs without a camera; a maxdisp the weights were not made for
    fails(&run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &out, &"--outputs", &"ply"]), 2, "--focal");
    fails(&run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &out, &"--maxdisp", &"192"]), 2, "maxdisp 32");
    fails(&run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &out, &"--focal=-1", &"--baseline", &"0.1"]), 2, "--focal");
    // an adapter that does not exist: bad usage, the adapters found listed
    fails(&run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &out, &"--adapter", &"no-such-gpu"]), 2, "no adapter matches 'no-such-gpu'");
    // ... and a failed run leaves no output folder behind (it is made at the first output)
    let fresh = d.join("fresh-out");
    fails(&run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &fresh, &"--adapter", &"no-such-gpu"]), 2, "no adapter matches");
    assert!(!fresh.exists(), "an empty output folder was left behind");
    // bench: an unwritable JSON path, a bad size
    fails(&run(&[&"bench", &"--width", &"64", &"--height", &"64", &"--json", &blocked]), 1, "--json");
    fails(&run(&[&"bench", &"--width", &"0"]), 2, "--width");
    // eval: not a dataset
    fails(&run(&[&"eval", &d.join("out-none"), &"--weights", &weights]), 2, "out-none");
    // no default weights: only checkable while the repository has none
    let default = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/drnet-default.safetensors");
    if !default.exists() {
        let o = Command::new(BIN).current_dir(&d).args(["infer", "l.png", "r.png"]).output().unwrap();
        fails(&o, 2, "--weights");
        assert!(text(&o.stderr).contains("drnet-default.safetensors"));
    }
    // bad usage from clap: exit 2, no panic
    let o = run(&[&"infer", &l]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).starts_with("error:"));
    // nothing was written anywhere
    assert!(!out.exists() || std::fs::read_dir(&out).unwrap().next().is_none());
}

/// Ground truth made from the engine's own output plus a known offset per column class
/// (x mod 4 -> 0.5, 1.5, 3.5, 4.5 px), row 0 invalid; class 3 is "occluded" in the masks.
const OFFSETS: [f32; 4] = [0.5, 1.5, 3.5, 4.5];

fn gt_from(pred: &io::FloatMap) -> (io::FloatMap, Vec<bool>) {
    let mut gt = pred.clone();
    let mut noc = vec![false; pred.data.len()];
    for y in 0..pred.height {
        for x in 0..pred.width {
            let i = y * pred.width + x;
            gt.data[i] = if y == 0 { f32::INFINITY } else { pred.data[i].max(0.0) + OFFSETS[x % 4] };
            noc[i] = y > 0 && x % 4 != 3;
        }
    }
    (gt, noc)
}

/// Hand-computed metrics of [`gt_from`]: (EPE, D1, bad-1..4, RMSE, pixels) on All and Noc.
fn expected(noc: bool) -> [f64; 8] {
    let offs: Vec<f64> = OFFSETS.iter().take(if noc { 3 } else { 4 }).map(|&o| o as f64).collect();
    let k = offs.len() as f64;
    let pct = |t: f64| 100.0 * offs.iter().filter(|&&o| o > t).count() as f64 / k;
    let pixels = (W as usize / 4) * offs.len() * (H as usize - 1);
    [
        offs.iter().sum::<f64>() / k,
        pct(3.0), // every offset over 3 px is also over 5 % of a gt below 60 px
        pct(1.0),
        pct(2.0),
        pct(3.0),
        pct(4.0),
        (offs.iter().map(|o| o * o).sum::<f64>() / k).sqrt(),
        pixels as f64,
    ]
}

fn check_metrics(m: &serde_json::Value, want: [f64; 8], tol_px: f64, what: &str) {
    let got = ["epe", "d1", "bad1", "bad2", "bad3", "bad4", "rmse", "pixels"].map(|k| m[k].as_f64().unwrap_or(f64::NAN));
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let tol = if i == 0 || i == 6 { tol_px } else { 1e-9 };
        assert!((g - w).abs() <= tol, "{what}: metric {i} is {g}, hand-computed {w}\n{m}");
    }
}

fn write_png16(path: &Path, w: usize, h: usize, v: &[u16]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w as u32, h as u32, v.to_vec()).unwrap().save(path).unwrap();
}

fn copy(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.parent().unwrap()).unwrap();
    std::fs::copy(from, to).unwrap();
}

#[test]
fn eval_reproduces_hand_computed_metrics_in_every_layout() {
    let d = temp_dir("eval");
    let (l, r) = write_pair(&d, "src/l.png", "src/r.png", 5);
    let weights = tiny_weights();
    ok(&run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &d.join("pred"), &"--outputs", &"pfm"]));
    let pred = io::read_pfm_map(d.join("pred/l_disp.pfm")).unwrap();
    let (gt, noc) = gt_from(&pred);
    let (w, h) = (gt.width, gt.height);
    let kitti: Vec<u16> = gt.data.iter().map(|&v| io::kitti_value(v)).collect();
    let kitti_noc: Vec<u16> = kitti.iter().zip(&noc).map(|(&v, &n)| if n { v } else { 0 }).collect();
    let mask: Vec<u16> = noc.iter().map(|&n| if n { 255 } else { 128 }).collect();
    let mask8 = |p: &Path| {
        let v: Vec<u8> = mask.iter().map(|&m| m as u8).collect();
        image::GrayImage::from_raw(w as u32, h as u32, v).unwrap().save(p).unwrap();
    };
    // (layout, root, has noc, ground truth quantised to 1/256)
    let mut cases: Vec<(&str, PathBuf, bool, bool)> = Vec::new();
    // KITTI 2015 under training/
    let k15 = d.join("kitti15");
    copy(&l, &k15.join("training/image_2/000000_10.png"));
    copy(&r, &k15.join("training/image_3/000000_10.png"));
    write_png16(&k15.join("training/disp_occ_0/000000_10.png"), w, h, &kitti);
    write_png16(&k15.join("training/disp_noc_0/000000_10.png"), w, h, &kitti_noc);
    cases.push(("kitti2015", k15, true, true));
    // KITTI 2012
    let k12 = d.join("kitti12");
    copy(&l, &k12.join("colored_0/000003_10.png"));
    copy(&r, &k12.join("colored_1/000003_10.png"));
    write_png16(&k12.join("disp_occ/000003_10.png"), w, h, &kitti);
    write_png16(&k12.join("disp_noc/000003_10.png"), w, h, &kitti_noc);
    cases.push(("kitti2012", k12, true, true));
    // Middlebury 2014 and ETH3D: scene folders
    for (layout, root, scene) in [("middlebury", d.join("mb2014"), "Adirondack"), ("eth3d", d.join("eth3d"), "delivery_area_1l")] {
        let s = root.join(scene);
        copy(&l, &s.join("im0.png"));
        copy(&r, &s.join("im1.png"));
        io::write_pfm_map(s.join("disp0GT.pfm"), &gt).unwrap();
        mask8(&s.join("mask0nocc.png"));
        std::fs::write(s.join("calib.txt"), "cam0=[50 0 32; 0 50 24; 0 0 1]\ncam1=[50 0 32; 0 50 24; 0 0 1]\ndoffs=0\nbaseline=200\nwidth=64\nheight=48\n").unwrap();
        cases.push((layout, root, true, false));
    }
    // SceneFlow
    let sf = d.join("sceneflow");
    copy(&l, &sf.join("frames_cleanpass/TEST/A/0000/left/0006.png"));
    copy(&r, &sf.join("frames_cleanpass/TEST/A/0000/right/0006.png"));
    std::fs::create_dir_all(sf.join("disparity/TEST/A/0000/left")).unwrap();
    io::write_pfm_map(sf.join("disparity/TEST/A/0000/left/0006.pfm"), &gt).unwrap();
    cases.push(("sceneflow", sf, false, false));
    // list file
    let lst = d.join("list");
    copy(&l, &lst.join("a/l.png"));
    copy(&r, &lst.join("a/r.png"));
    io::write_pfm_map(lst.join("a/gt.pfm"), &gt).unwrap();
    std::fs::write(lst.join("pairs.txt"), "a/l.png a/r.png a/gt.pfm\n").unwrap();
    cases.push(("list", lst.join("pairs.txt"), false, false));

    for (i, (layout, root, has_noc, quantised)) in cases.iter().enumerate() {
        let json = d.join(format!("{layout}.json"));
        // auto-detection for half the cases, the explicit layout for the others
        let lay = if i % 2 == 0 { "auto" } else { layout };
        let mut a: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"eval", root, &"--layout", &lay, &"--weights", &weights, &"--json", &json];
        let csv = d.join("kitti.csv");
        let save = d.join("saved");
        if i == 0 {
            a.extend([&"--csv" as &dyn AsRef<std::ffi::OsStr>, &csv, &"--save-dir", &save]);
        }
        let stdout = ok(&run(&a));
        assert!(stdout.contains("D1(>3px&>5%)") && stdout.contains("bad-4(>4px)"), "thresholds not printed:\n{stdout}");
        let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(j["layout"], *layout, "{j}");
        assert_eq!(j["pairs"].as_array().unwrap().len(), 1);
        let tol = if *quantised { 3e-3 } else { 1e-4 };
        check_metrics(&j["summary"]["all"], expected(false), tol, &format!("{layout} all"));
        check_metrics(&j["pairs"][0]["all"], expected(false), tol, &format!("{layout} pair all"));
        if *has_noc {
            check_metrics(&j["summary"]["noc"], expected(true), tol, &format!("{layout} noc"));
        } else {
            assert!(j["summary"]["noc"].is_null(), "{layout}: no mask, no Noc figures");
        }
        if i == 0 {
            let text = std::fs::read_to_string(&csv).unwrap();
            assert!(text.starts_with("name,set,pixels,epe,d1,bad1,bad2,bad3,bad4,rmse\n"), "{text}");
            assert!(text.contains("000000_10,all,") && text.contains("SUMMARY,noc,"), "{text}");
            for f in ["000000_10_disp.png", "000000_10_disp_color.png", "000000_10_gt_color.png", "000000_10_err.png"] {
                let img = image::open(save.join(f)).unwrap();
                assert_eq!((img.width(), img.height()), (W, H), "{f}");
            }
            let saved = io::read_kitti_disparity(save.join("000000_10_disp.png")).unwrap();
            for (a, b) in saved.data.iter().zip(&pred.data) {
                if *b > 0.0 {
                    assert!((a - b).abs() <= 1.0 / 256.0);
                }
            }
        }
    }
}

#[test]
fn bench_runs_small_and_its_json_parses() {
    let d = temp_dir("bench");
    let json = d.join("bench.json");
    let weights = tiny_weights();
    let stdout = ok(&run(&[
        &"bench", &"--weights", &weights, &"--width", &"64", &"--height", &"64", &"--runs", &"2", &"--warmup", &"0",
        &"--per-layer", &"--json", &json,
    ]));
    for want in ["stage", "feature extraction", "cost volume", "refinement", "GMac", "GFLOP/s", "share", "FPS", "peak device memory", "adapter:"] {
        assert!(stdout.contains(want), "'{want}' missing:\n{stdout}");
    }
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for k in ["adapter", "width", "height", "maxdisp", "refinement", "regression", "timing", "stages", "layers", "total_ms", "fps", "total_gmac", "peak_memory_bytes", "activation_bytes", "weight_bytes"] {
        assert!(!j[k].is_null(), "key '{k}' missing: {j}");
    }
    assert_eq!(j["width"], 64);
    assert_eq!(j["maxdisp"], 32);
    assert_eq!(j["run_ms"].as_array().unwrap().len(), 2);
    let stages = j["stages"].as_array().unwrap();
    assert!(stages.len() >= 8, "{j}");
    let share: f64 = stages.iter().map(|s| s["share"].as_f64().unwrap()).sum();
    assert!((share - 1.0).abs() < 1e-6, "stage shares sum to {share}");
    let gmac: f64 = stages.iter().map(|s| s["gmac"].as_f64().unwrap()).sum();
    assert!((gmac - j["total_gmac"].as_f64().unwrap()).abs() < 1e-9);
    assert!(j["layers"].as_array().unwrap().len() > stages.len());
    // each convolution's kind names its algorithm: the direct kernel (stride 2), F(2x2) and
    // F(4x4) in 2D (rows 23-28 and the refinement on F(4x4)), F(2x4x4) in 3D
    let kinds: Vec<&str> = j["layers"].as_array().unwrap().iter().filter_map(|l| l["kind"].as_str()).collect();
    for want in ["conv", "conv F(2x2)", "conv F(4x4)", "conv F(2x4x4)"] {
        assert!(kinds.contains(&want), "no layer of kind '{want}': {kinds:?}");
    }
    assert!(stdout.contains("conv F(4x4)"), "the table names the kinds:\n{stdout}");
    assert!(j["total_ms"].as_f64().unwrap() > 0.0);
    assert_eq!(j["peak_memory_bytes"].as_u64(), Some(j["activation_bytes"].as_u64().unwrap() + j["weight_bytes"].as_u64().unwrap()));
    // without a weight file: the default architecture with seeded random weights
    let json2 = d.join("random.json");
    let stdout = ok(&run(&[
        &"bench", &"--unrefined", &"--maxdisp", &"16", &"--width", &"32", &"--height", &"32", &"--runs", &"1",
        &"--warmup", &"0", &"--json", &json2, &"--mode-window", &"4", &"--scale", &"1.5",
    ]));
    assert!(stdout.contains("seeded random weights") && stdout.contains("without refinement"), "{stdout}");
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json2).unwrap()).unwrap();
    assert_eq!(j["refinement"], false);
    assert_eq!(j["regression"], "mode window +-4");
    // --scale 1.5: the network runs at 48x48, padded to 64x64
    assert_eq!(j["scale"], 1.5);
    assert_eq!((j["padded_width"].as_u64(), j["padded_height"].as_u64()), (Some(64), Some(64)), "{j}");
    assert_eq!(j["config"]["feature_blocks"], serde_json::json!([3, 15, 6]));
    assert!(j["layers"].is_null());
    assert!(j["stages"].as_array().unwrap().iter().all(|s| s["name"] != "refinement"));
    assert_eq!(j["subpixel"], false);
    assert!(j["median"].is_null() && j["post_bytes"] == 0);
    // with post-processing: one more stage (a row per filter per layer), counted in the total
    let json3 = d.join("post.json");
    let stdout = ok(&run(&[
        &"bench", &"--weights", &weights, &"--width", &"48", &"--height", &"40", &"--runs", &"1", &"--warmup", &"0",
        &"--per-layer", &"--subpixel", &"--median", &"3", &"--json", &json3,
    ]));
    assert!(stdout.contains("sub-pixel") && stdout.contains("post-processing"), "{stdout}");
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json3).unwrap()).unwrap();
    assert_eq!(j["subpixel"], true);
    assert!(j["median"].as_str().unwrap().contains('3'), "{j}");
    let stages = j["stages"].as_array().unwrap();
    let post = stages.last().unwrap();
    assert_eq!(post["name"], "post-processing", "{j}");
    assert!(post["ms"].as_f64().unwrap() > 0.0);
    let layers = j["layers"].as_array().unwrap();
    let kinds: Vec<&str> = layers.iter().filter(|l| l["stage"] == "post-processing").map(|l| l["kind"].as_str().unwrap()).collect();
    // the two filters, then the crop that makes the answer
    assert_eq!(kinds, ["subpixel", "median", "image"], "{j}");
    assert!(j["post_bytes"].as_u64().unwrap() > 0);
    assert_eq!(
        j["peak_memory_bytes"].as_u64(),
        Some(j["activation_bytes"].as_u64().unwrap() + j["weight_bytes"].as_u64().unwrap() + j["post_bytes"].as_u64().unwrap())
    );
}

/// A pair whose disparity (120 px) is past what the default weights cover at scale 1.5 (64 px
/// of the pair's): infer warns and names half the scale; at --scale 0.5 it finds the disparity
/// and does not warn.
#[test]
fn infer_warns_when_the_disparities_reach_past_the_networks_range() {
    let d = temp_dir("range");
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/drnet-default.safetensors");
    let (w, h, shift) = (320u32, 96u32, 120u32);
    let mut s = 7u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 56) as u8
    };
    // 2x2-px random blocks; right(x) = left(x + 120)
    let blocks: Vec<[u8; 3]> = (0..(h / 2) * ((w + shift) / 2)).map(|_| [next(), next(), next()]).collect();
    let crop = |x0: u32| image::RgbImage::from_fn(w, h, |x, y| image::Rgb(blocks[((y / 2) * ((w + shift) / 2) + (x + x0) / 2) as usize]));
    let (l, r) = (d.join("l.png"), d.join("r.png"));
    crop(0).save(&l).unwrap();
    crop(shift).save(&r).unwrap();
    let said = |o: &std::process::Output| text(&o.stdout) + &text(&o.stderr);
    let o = run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &d.join("a"), &"--outputs", &"pfm", &"--scale", &"1.5"]);
    ok(&o);
    assert!(said(&o).contains("reach the top of what the network covers at scale 1.5") && said(&o).contains("--scale 0.75 covers twice"), "{}", said(&o));
    let o = run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &d.join("b"), &"--outputs", &"pfm", &"--scale", &"0.5"]);
    ok(&o);
    assert!(!said(&o).contains("reach the top"), "{}", said(&o));
    let disp = drnet_wgpu::io::read_pfm(d.join("b").join("l_disp.pfm")).unwrap();
    let right_part: Vec<f32> = disp.data.chunks(w as usize).flat_map(|row| row[shift as usize + 8..].to_vec()).collect();
    let near = right_part.iter().filter(|v| (**v - shift as f32).abs() < 3.0).count();
    assert!(near * 10 > right_part.len() * 9, "at scale 0.5 the 120 px disparity is found ({near} of {})", right_part.len());
}

/// `--outputs right` writes the right view's disparity; `--lr-check PX` writes as invalid (0)
/// exactly the left pixels whose right view disagrees by more than PX, and says how many.
#[test]
fn infer_right_view_and_left_right_check() {
    let d = temp_dir("infer-lr");
    let (l, r) = write_pair(&d, "scene.png", "scene_r.png", 3);
    let weights = tiny_weights();
    let (plain, checked) = (d.join("plain"), d.join("checked"));
    ok(&run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &plain, &"--outputs", &"pfm,right", &"--scale", &"1"]));
    let stdout = ok(&run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &checked, &"--outputs", &"pfm", &"--scale", &"1", &"--lr-check", &"1"]));
    assert!(stdout.contains("left-right check removed"), "{stdout}");
    let left = io::read_pfm_map(plain.join("scene_disp.pfm")).unwrap();
    let right = io::read_pfm_map(plain.join("scene_disp_right.pfm")).unwrap();
    let got = io::read_pfm_map(checked.join("scene_disp.pfm")).unwrap();
    assert_eq!((right.width, right.height), (left.width, left.height));
    let off = drnet_wgpu::metrics::lr_discrepancy(&left.data, &right.data, left.width);
    let masked = off.iter().filter(|e| !(**e <= 1.0)).count();
    assert!(masked > 0 && masked < off.len(), "the tiny network's views agree everywhere or nowhere ({masked})");
    for i in 0..off.len() {
        let want = if off[i] <= 1.0 { left.data[i] } else { 0.0 };
        assert_eq!(got.data[i], want, "pixel {i}: discrepancy {}", off[i]);
    }
    let bad = run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &checked, &"--lr-check", &"-1"]);
    assert_eq!(bad.status.code(), Some(2), "{}", text(&bad.stderr));
}

/// `--estimate` prints the run's cost before it starts (a large pair gets it by itself): the
/// work in GMac, equal to the network's at that size, the plan's device memory and a time
/// from a calibration run; the run then goes on as without it. A small pair without the flag
/// gets no estimate.
#[test]
fn infer_estimates_the_cost_first() {
    let d = temp_dir("infer-estimate");
    let (l, r) = write_pair(&d, "scene.png", "scene_r.png", 5);
    let weights = tiny_weights();
    let stdout = ok(&run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &d.join("e"), &"--outputs", &"pfm", &"--scale", &"1", &"--estimate"]));
    let line = stdout.lines().find(|s| s.starts_with("estimate for the ")).unwrap_or_else(|| panic!("no estimate: {stdout}"));
    assert!(line.contains(" s a run") && line.contains("device memory") && line.contains("calibration run"), "{line}");
    let gmac: f64 = line.split("; ").find_map(|p| p.strip_suffix(" GMac")).and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("{line}"));
    assert!(gmac > 0.0, "{line}");
    assert!(!line.contains("automatic scale"), "a fixed scale runs once: {line}");
    io::read_pfm_map(d.join("e").join("scene_disp.pfm")).unwrap();
    let plain = ok(&run(&[&"infer", &l, &r, &"--weights", &weights, &"--out", &d.join("p"), &"--outputs", &"pfm", &"--scale", &"1"]));
    assert!(!plain.contains("estimate for"), "{plain}");
    // the same work as the network's at that size (bench counts it from the recorded graph)
    let j = d.join("bench.json");
    let (w, h) = image::image_dimensions(&l).unwrap();
    ok(&run(&[&"bench", &"--weights", &weights, &"--width", &w.to_string(), &"--height", &h.to_string(), &"--runs", &"1", &"--warmup", &"0", &"--json", &j]));
    let b: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    let macs = b["total_gmac"].as_f64().unwrap_or_else(|| panic!("no total_gmac in {b}")) * 1e9;
    assert!((macs / 1e9 - gmac).abs() <= 0.05 + 1e-3 * gmac, "estimate {gmac} GMac, bench {} GMac", macs / 1e9);
}
