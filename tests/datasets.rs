//! Dataset discovery on tiny synthetic folder trees, one per layout.

use drnet_wgpu::datasets::{self, detect_layout, discover, GtKind, Layout, NocMask};
use drnet_wgpu::io::{self, FloatMap};
use drnet_wgpu::Error;
use std::path::Path;

mod common;
use common::TempDir;

fn png(path: &Path) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    image::RgbImage::from_pixel(2, 2, image::Rgb([10, 20, 30])).save(path).unwrap();
}

fn kitti_gt(path: &Path, data: Vec<f32>) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    io::write_kitti_disparity(path, &FloatMap::new(2, 2, data).unwrap()).unwrap();
}

fn pfm(path: &Path, data: Vec<f32>) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    io::write_pfm_map(path, &FloatMap::new(2, 2, data).unwrap()).unwrap();
}

fn text(path: &Path, s: &str) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, s).unwrap();
}

const KITTI2012_CALIB: &str = "P0: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P1: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P2: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P3: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
";

#[test]
fn kitti2012_under_training() {
    let d = TempDir::new("k12");
    let t = d.path().join("training");
    for f in ["000000_10.png", "000000_11.png", "000001_10.png"] {
        png(&t.join("colored_0").join(f));
        png(&t.join("colored_1").join(f));
    }
    kitti_gt(&t.join("disp_occ/000000_10.png"), vec![1.0, 2.0, 0.0, 4.0]);
    kitti_gt(&t.join("disp_noc/000000_10.png"), vec![1.0, 0.0, 0.0, 4.0]);
    text(&t.join("calib/000000.txt"), KITTI2012_CALIB);

    assert_eq!(detect_layout(d.path()).unwrap(), Layout::Kitti2012);
    let ds = discover(d.path(), None).unwrap();
    assert_eq!(ds.layout, Layout::Kitti2012);
    let names: Vec<&str> = ds.pairs.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["000000_10", "000001_10"], "only frame 10 of each pair");
    let p = &ds.pairs[0];
    assert_eq!(p.left, t.join("colored_0/000000_10.png"));
    assert_eq!(p.right, t.join("colored_1/000000_10.png"));
    assert_eq!(p.gt.as_deref(), Some(t.join("disp_occ/000000_10.png").as_path()));
    assert_eq!(p.gt_kind, GtKind::Kitti16);
    assert_eq!(p.noc_mask, Some(NocMask::KittiDisparity(t.join("disp_noc/000000_10.png"))));
    let cam = p.calib.unwrap();
    assert!((cam.focal_px - 721.5377).abs() < 1e-3);
    assert!((cam.baseline_m - (44.85728 + 339.5242) / 721.5377).abs() < 1e-5, "{}", cam.baseline_m);
    assert!((cam.cx.unwrap() - 609.5593).abs() < 1e-3);
    // ground truth and the noc set load
    let gt = p.load_gt().unwrap().unwrap();
    assert_eq!(gt.data[..2], [1.0, 2.0]);
    assert!(gt.data[2].is_infinite());
    assert_eq!(p.load_noc_mask(2, 2).unwrap().unwrap(), vec![true, false, false, true]);
    assert!(p.load_noc_mask(3, 2).is_err(), "size mismatch");
    // the frame without ground truth (a test split)
    let q = &ds.pairs[1];
    assert!(q.gt.is_none() && q.noc_mask.is_none() && q.calib.is_none());
    assert!(q.load_gt().unwrap().is_none());
}

#[test]
fn kitti2015_at_root() {
    let d = TempDir::new("k15");
    let r = d.path();
    for f in ["000007_10.png", "000003_10.png", "000003_11.png"] {
        png(&r.join("image_2").join(f));
        png(&r.join("image_3").join(f));
    }
    kitti_gt(&r.join("disp_occ_0/000003_10.png"), vec![1.0, 2.0, 3.0, 4.0]);
    kitti_gt(&r.join("disp_noc_0/000003_10.png"), vec![1.0, 2.0, 0.0, 0.0]);
    text(
        &r.join("calib_cam_to_cam/000003.txt"),
        "S_02: 1.0 2.0\nP_rect_02: 700 0 600 47 0 700 180 0 0 0 1 0\nP_rect_03: 700 0 600 -331 0 700 180 0 0 0 1 0\n",
    );
    let ds = discover(r, None).unwrap();
    assert_eq!(ds.layout, Layout::Kitti2015);
    let names: Vec<&str> = ds.pairs.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["000003_10", "000007_10"], "sorted");
    let p = &ds.pairs[0];
    assert_eq!(p.gt.as_deref(), Some(r.join("disp_occ_0/000003_10.png").as_path()));
    assert_eq!(p.noc_mask.as_ref().unwrap().path(), r.join("disp_noc_0/000003_10.png"));
    let cam = p.calib.unwrap();
    assert_eq!(cam.focal_px, 700.0);
    assert!((cam.baseline_m - 0.54).abs() < 1e-6);
    assert!(ds.pairs[1].gt.is_none());
    // forcing the wrong KITTI layout is an error that says what was expected
    let e = discover(r, Some(Layout::Kitti2012)).unwrap_err().to_string();
    assert!(e.contains("colored_0"), "{e}");
}

#[test]
fn kitti_missing_right_image_is_an_error() {
    let d = TempDir::new("k15r");
    png(&d.path().join("image_2/000000_10.png"));
    std::fs::create_dir_all(d.path().join("image_3")).unwrap();
    let e = discover(d.path(), None).unwrap_err();
    assert!(matches!(e, Error::Dataset { .. }));
    assert!(e.to_string().contains("right image missing"), "{e}");
}

const MB_CALIB: &str = "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]
cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]
doffs=131.111
baseline=193.001
width=2964
height=1988
ndisp=280
isint=0
vmin=31
vmax=257
dyavg=0.918
dymax=1.516
";

#[test]
fn middlebury2014_scenes() {
    let d = TempDir::new("mb");
    let q = d.path().join("MiddEval3/trainingQ");
    let a = q.join("Adirondack");
    png(&a.join("im0.png"));
    png(&a.join("im1.png"));
    pfm(&a.join("disp0GT.pfm"), vec![5.0, f32::INFINITY, 7.0, 8.0]);
    std::fs::create_dir_all(&a).unwrap();
    image::GrayImage::from_raw(2, 2, vec![255, 128, 0, 255]).unwrap().save(a.join("mask0nocc.png")).unwrap();
    text(&a.join("calib.txt"), MB_CALIB);
    let art = q.join("ArtL");
    png(&art.join("im0.png"));
    png(&art.join("im1.png"));
    text(&d.path().join("MiddEval3/readme.txt"), "not a scene");

    let ds = discover(d.path(), None).unwrap();
    assert_eq!(ds.layout, Layout::Middlebury2014);
    let names: Vec<&str> = ds.pairs.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["MiddEval3/trainingQ/Adirondack", "MiddEval3/trainingQ/ArtL"]);
    let p = &ds.pairs[0];
    assert_eq!(p.left, a.join("im0.png"));
    assert_eq!(p.right, a.join("im1.png"));
    assert_eq!(p.gt_kind, GtKind::Pfm);
    assert_eq!(p.noc_mask, Some(NocMask::Png255(a.join("mask0nocc.png"))));
    let cam = p.calib.unwrap();
    assert!((cam.focal_px - 3997.684).abs() < 1e-3);
    assert!((cam.baseline_m - 0.193001).abs() < 1e-7, "baseline in mm becomes metres");
    assert!((cam.doffs - 131.111).abs() < 1e-4);
    assert!((cam.cx.unwrap() - 1176.728).abs() < 1e-3 && (cam.cy.unwrap() - 1011.728).abs() < 1e-3);
    let gt = p.load_gt().unwrap().unwrap();
    assert_eq!(gt.data[0], 5.0);
    assert!(gt.data[1].is_infinite());
    assert_eq!(p.load_noc_mask(2, 2).unwrap().unwrap(), vec![true, false, false, true], "255 = non-occluded");
    let art_pair = &ds.pairs[1];
    assert!(art_pair.gt.is_none() && art_pair.noc_mask.is_none() && art_pair.calib.is_none());

    // one scene folder on its own, and the full-size "disp0.pfm" name
    pfm(&art.join("disp0.pfm"), vec![1.0; 4]);
    let one = discover(&art, None).unwrap();
    assert_eq!(one.layout, Layout::Middlebury2014);
    assert_eq!(one.pairs.len(), 1);
    assert_eq!(one.pairs[0].name, "ArtL");
    assert_eq!(one.pairs[0].gt.as_deref(), Some(art.join("disp0.pfm").as_path()));
}

#[test]
fn eth3d_two_view() {
    let d = TempDir::new("e3");
    for s in ["delivery_area_1l", "electro_2s"] {
        let dir = d.path().join(s);
        png(&dir.join("im0.png"));
        png(&dir.join("im1.png"));
        pfm(&dir.join("disp0GT.pfm"), vec![1.0, 2.0, 3.0, f32::INFINITY]);
        image::GrayImage::from_raw(2, 2, vec![255; 4]).unwrap().save(dir.join("mask0nocc.png")).unwrap();
        text(
            &dir.join("calib.txt"),
            "cam0=[541.764 0 553.869; 0 541.764 232.396; 0 0 1]\ncam1=[541.764 0 553.869; 0 541.764 232.396; 0 0 1]\ndoffs=0\nbaseline=59.8269\nwidth=942\nheight=489\nndisp=64\n",
        );
    }
    let ds = discover(d.path(), None).unwrap();
    assert_eq!(ds.layout, Layout::Eth3d);
    let names: Vec<&str> = ds.pairs.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["delivery_area_1l", "electro_2s"]);
    let p = &ds.pairs[0];
    assert_eq!(p.gt.as_deref(), Some(d.path().join("delivery_area_1l/disp0GT.pfm").as_path()));
    assert!(matches!(p.noc_mask, Some(NocMask::Png255(_))));
    let cam = p.calib.unwrap();
    assert!((cam.baseline_m - 0.0598269).abs() < 1e-7);
    assert_eq!(cam.doffs, 0.0);
    // the explicit override reads the same tree as Middlebury
    assert_eq!(discover(d.path(), Some(Layout::Middlebury2014)).unwrap().pairs.len(), 2);

    // a tree whose path names ETH3D is ETH3D whatever the scene names
    let named = d.path().join("eth3d_two_view_training");
    png(&named.join("Scene/im0.png"));
    png(&named.join("Scene/im1.png"));
    assert_eq!(detect_layout(&named).unwrap(), Layout::Eth3d);
}

#[test]
fn sceneflow_frames_and_disparity() {
    let d = TempDir::new("sf");
    let r = d.path();
    let things = "TRAIN/A/0000";
    let driving = "15mm_focallength/scene_backwards/fast";
    for f in ["0006.png", "0007.png"] {
        png(&r.join("frames_cleanpass").join(things).join("left").join(f));
        png(&r.join("frames_cleanpass").join(things).join("right").join(f));
    }
    png(&r.join("frames_cleanpass").join(driving).join("left/0001.png"));
    png(&r.join("frames_cleanpass").join(driving).join("right/0001.png"));
    // the final pass is ignored when the clean pass exists
    png(&r.join("frames_finalpass").join(things).join("left/0006.png"));
    png(&r.join("frames_finalpass").join(things).join("right/0006.png"));
    pfm(&r.join("disparity").join(things).join("left/0006.pfm"), vec![1.0, 2.0, 3.0, 4.0]);
    pfm(&r.join("disparity").join(things).join("right/0006.pfm"), vec![1.0, 2.0, 3.0, 4.0]);
    pfm(&r.join("disparity").join(driving).join("left/0001.pfm"), vec![9.0; 4]);

    let ds = discover(r, None).unwrap();
    assert_eq!(ds.layout, Layout::SceneFlow);
    let names: Vec<&str> = ds.pairs.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["15mm_focallength/scene_backwards/fast/0001", "TRAIN/A/0000/0006", "TRAIN/A/0000/0007"]);
    let p = &ds.pairs[1];
    assert_eq!(p.left, r.join("frames_cleanpass").join(things).join("left/0006.png"));
    assert_eq!(p.right, r.join("frames_cleanpass").join(things).join("right/0006.png"));
    assert_eq!(p.gt.as_deref(), Some(r.join("disparity").join(things).join("left/0006.pfm").as_path()));
    assert_eq!(p.gt_kind, GtKind::Pfm);
    assert!(p.noc_mask.is_none() && p.calib.is_none());
    assert_eq!(p.load_gt().unwrap().unwrap().data, vec![1.0, 2.0, 3.0, 4.0]);
    assert!(ds.pairs[2].gt.is_none(), "0007 has no disparity");
    // a split is a filter on the name
    assert_eq!(ds.pairs.iter().filter(|p| p.name.starts_with("TRAIN/")).count(), 2);
}

#[test]
fn sceneflow_subsets_side_by_side() {
    let d = TempDir::new("sf3");
    for (subset, rel) in [("FlyingThings3D", "TEST/B/0001"), ("Monkaa", "a_rain_of_stones_x2")] {
        let r = d.path().join(subset);
        png(&r.join("frames_finalpass").join(rel).join("left/0000.png"));
        png(&r.join("frames_finalpass").join(rel).join("right/0000.png"));
        pfm(&r.join("disparity").join(rel).join("left/0000.pfm"), vec![2.0; 4]);
    }
    let ds = discover(d.path(), None).unwrap();
    assert_eq!(ds.layout, Layout::SceneFlow);
    let names: Vec<&str> = ds.pairs.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["FlyingThings3D/TEST/B/0001/0000", "Monkaa/a_rain_of_stones_x2/0000"]);
    assert!(ds.pairs.iter().all(|p| p.gt.is_some()));
}

#[test]
fn list_file_pairs() {
    let d = TempDir::new("list");
    let r = d.path();
    png(&r.join("img/a_l.png"));
    png(&r.join("img/a_r.png"));
    png(&r.join("img/b_l.png"));
    png(&r.join("img/b_r.png"));
    kitti_gt(&r.join("gt/a.png"), vec![1.0; 4]);
    pfm(&r.join("gt/b.pfm"), vec![1.0; 4]);
    let abs_left = r.join("img/b_l.png");
    let list = r.join("pairs.txt");
    text(
        &list,
        &format!(
            "# left right gt\n\nimg/a_l.png  img/a_r.png\tgt/a.png   # trailing comment\n{} img/b_r.png gt/b.pfm\nimg/a_l.png img/a_r.png\n",
            abs_left.display()
        ),
    );
    assert_eq!(detect_layout(&list).unwrap(), Layout::List);
    let ds = discover(&list, None).unwrap();
    assert_eq!(ds.layout, Layout::List);
    assert_eq!(ds.pairs.len(), 3);
    let a = &ds.pairs[0];
    assert_eq!(a.name, "img/a_l");
    assert_eq!(a.left, r.join("img/a_l.png"));
    assert_eq!(a.right, r.join("img/a_r.png"));
    assert_eq!(a.gt.as_deref(), Some(r.join("gt/a.png").as_path()));
    assert_eq!(a.gt_kind, GtKind::Kitti16);
    let b = &ds.pairs[1];
    assert_eq!(b.left, abs_left, "absolute paths are kept");
    assert_eq!(b.gt_kind, GtKind::Pfm);
    assert_eq!(b.load_gt().unwrap().unwrap().data, vec![1.0; 4]);
    assert!(ds.pairs[2].gt.is_none());

    // errors give the line number
    let bad = r.join("bad.txt");
    text(&bad, "img/a_l.png img/a_r.png\nonly_one.png\n");
    let e = datasets::read_list_file(&bad).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("left right [gt]"), "{e}");
    let missing = r.join("missing.txt");
    text(&missing, "img/a_l.png img/nope.png\n");
    let e = discover(&missing, None).unwrap_err().to_string();
    assert!(e.contains("line 1") && e.contains("nope.png"), "{e}");
    let empty = r.join("empty.txt");
    text(&empty, "# nothing\n");
    assert!(discover(&empty, None).unwrap_err().to_string().contains("no stereo pairs"));
}

#[test]
fn no_layout_matches() {
    let d = TempDir::new("none");
    text(&d.path().join("photos/cat.png"), "x");
    let e = discover(d.path(), None).unwrap_err();
    match &e {
        Error::Dataset { path, message } => {
            assert_eq!(path, d.path());
            for what in ["KITTI 2012", "colored_0", "image_2", "Middlebury", "im0.png", "ETH3D", "SceneFlow", "frames_cleanpass", "list file"] {
                assert!(message.contains(what), "message lacks '{what}': {message}");
            }
        }
        other => panic!("{other:?}"),
    }
    let gone = d.path().join("does-not-exist");
    assert!(discover(&gone, None).unwrap_err().to_string().contains("no such file or folder"));
    // a layout that matches the folder but has no pairs
    std::fs::create_dir_all(d.path().join("k/colored_0")).unwrap();
    std::fs::create_dir_all(d.path().join("k/colored_1")).unwrap();
    let e = discover(d.path().join("k"), None).unwrap_err().to_string();
    assert!(e.contains("no stereo pairs") && e.contains("kitti2012"), "{e}");
}

#[test]
fn layout_names_parse() {
    for l in Layout::ALL {
        assert_eq!(l.name().parse::<Layout>().unwrap(), l);
    }
    assert_eq!("KITTI-2015".parse::<Layout>().unwrap(), Layout::Kitti2015);
    assert_eq!("Middlebury2014".parse::<Layout>().unwrap(), Layout::Middlebury2014);
    let e = "nyu".parse::<Layout>().unwrap_err().to_string();
    assert!(e.contains("kitti2012") && e.contains("sceneflow"), "{e}");
}

#[test]
fn calib_parsers() {
    assert!(datasets::parse_middlebury_calib("cam0=[1 0 2; 0 1 3; 0 0 1]\n").is_none(), "needs baseline");
    assert!(datasets::parse_middlebury_calib("cam0=[1 0 2]\nbaseline=5\n").is_none());
    let c = datasets::parse_middlebury_calib("baseline=100\ncam0=[500 0 20; 0 500 10; 0 0 1]\n").unwrap();
    assert_eq!((c.focal_px, c.baseline_m, c.doffs), (500.0, 0.1, 0.0));
    assert!(datasets::parse_kitti_calib("P2: 1 2 3\n", "P2", "P3").is_none());
}
