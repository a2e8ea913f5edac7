//! Discovery of evaluation pairs in the standard stereo dataset layouts.
//!
//! [`discover`] takes a folder (or a list file) and an optional [`Layout`]; without one it
//! recognises the layout from the folder's contents ([`detect_layout`]):
//!
//! * **List file** (any regular file): one pair per line, `left right [gt]`, whitespace
//!   separated, paths relative to the list file's folder (absolute paths kept); a token
//!   starting with `#` starts a comment; blank lines are skipped. Ground truth ending in
//!   `.pfm` is PFM, anything else a KITTI 16-bit PNG.
//! * **KITTI 2012**: `colored_0/`, `colored_1/` (in the folder or its `training/`), frames
//!   `NNNNNN_10.png`, ground truth `disp_occ/` (All) and `disp_noc/` (its valid pixels are
//!   the Noc set), calibration `calib/NNNNNN.txt` (`P2:` / `P3:` rows).
//! * **KITTI 2015**: the same with `image_2/`, `image_3/`, `disp_occ_0/`, `disp_noc_0/` and
//!   `calib_cam_to_cam/NNNNNN.txt` (`P_rect_02:` / `P_rect_03:`).
//! * **Middlebury 2014** and **ETH3D two-view**: scene folders (the folder itself, or
//!   folders up to three levels below it) holding `im0.png` and `im1.png`, ground truth
//!   `disp0GT.pfm` (or `disp0.pfm`; `inf` = unknown), `mask0nocc.png` (255 = non-occluded)
//!   and `calib.txt` (`cam0=[f 0 cx; 0 f cy; 0 0 1]`, `doffs=`, `baseline=` in mm). The two
//!   layouts are the same on disk; a tree is taken as ETH3D when its path names ETH3D
//!   (`eth3d`, `two_view`) or every scene is named like `delivery_area_1l`, otherwise as
//!   Middlebury.
//! * **SceneFlow** (FlyingThings3D, Driving, Monkaa): a folder with `frames_cleanpass/`
//!   (preferred) or `frames_finalpass/` and `disparity/`, where every `.../left/NNNN.png`
//!   has its `.../right/NNNN.png` and `disparity/.../left/NNNN.pfm`; also a folder whose
//!   sub-folders are such trees (the three subsets side by side). No calibration is given.
//!   Names keep the path (`TRAIN/A/0000/0006`), so a split is a filter on the name.
//!
//! Pairs are sorted by name, except in a list file, where they keep the file's order.

use crate::error::{Error, Result};
use crate::io::disparity::{read_kitti_disparity, read_pfm_map, Camera, FloatMap};
use crate::io::image::load_gray8;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A dataset layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum Layout {
    Kitti2012,
    Kitti2015,
    Middlebury2014,
    Eth3d,
    SceneFlow,
    List,
}

impl Layout {
    pub const ALL: [Layout; 6] =
        [Layout::Kitti2012, Layout::Kitti2015, Layout::Middlebury2014, Layout::Eth3d, Layout::SceneFlow, Layout::List];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Kitti2012 => "kitti2012",
            Layout::Kitti2015 => "kitti2015",
            Layout::Middlebury2014 => "middlebury",
            Layout::Eth3d => "eth3d",
            Layout::SceneFlow => "sceneflow",
            Layout::List => "list",
        }
    }
}

impl std::fmt::Display for Layout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Layout {
    type Err = Error;
    fn from_str(s: &str) -> Result<Layout> {
        let k = s.to_ascii_lowercase().replace(['-', '_', ' '], "");
        Ok(match k.as_str() {
            "kitti2012" | "kitti12" => Layout::Kitti2012,
            "kitti2015" | "kitti15" => Layout::Kitti2015,
            "middlebury" | "middlebury2014" | "mb" => Layout::Middlebury2014,
            "eth3d" => Layout::Eth3d,
            "sceneflow" => Layout::SceneFlow,
            "list" => Layout::List,
            _ => {
                return Err(Error::InvalidArgument(format!(
                    "unknown dataset layout '{s}'; one of: {}",
                    Layout::ALL.map(|l| l.name()).join(", ")
                )))
            }
        })
    }
}

/// How a ground-truth disparity file is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum GtKind {
    /// 16-bit PNG, value / 256, 0 = invalid.
    Kitti16,
    /// PFM, `inf` = invalid.
    Pfm,
}

/// Where a pair's non-occluded pixel set comes from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub enum NocMask {
    /// A KITTI `disp_noc` disparity: its valid (non-zero) pixels are non-occluded.
    KittiDisparity(PathBuf),
    /// An 8-bit mask image where 255 = non-occluded (Middlebury, ETH3D `mask0nocc.png`).
    Png255(PathBuf),
}

impl NocMask {
    pub fn path(&self) -> &Path {
        match self {
            NocMask::KittiDisparity(p) | NocMask::Png255(p) => p,
        }
    }

    /// Loads the mask (true = non-occluded), row-major, with its size.
    pub fn load(&self) -> Result<(usize, usize, Vec<bool>)> {
        match self {
            NocMask::KittiDisparity(p) => {
                let m = read_kitti_disparity(p)?;
                Ok((m.width, m.height, m.valid_mask()))
            }
            NocMask::Png255(p) => {
                let (w, h, v) = load_gray8(p)?;
                Ok((w, h, v.into_iter().map(|x| x == 255).collect()))
            }
        }
    }
}

/// One evaluation pair.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Pair {
    pub name: String,
    pub left: PathBuf,
    pub right: PathBuf,
    pub gt: Option<PathBuf>,
    /// Storage of `gt` (meaningful when `gt` is present).
    pub gt_kind: GtKind,
    pub noc_mask: Option<NocMask>,
    /// Focal length (px), baseline (m) and principal point, where the dataset gives them.
    pub calib: Option<Camera>,
}

impl Pair {
    /// Loads the ground truth (`+inf` = invalid), `None` when the pair has none.
    pub fn load_gt(&self) -> Result<Option<FloatMap>> {
        let Some(p) = &self.gt else { return Ok(None) };
        Ok(Some(match self.gt_kind {
            GtKind::Kitti16 => read_kitti_disparity(p)?,
            GtKind::Pfm => read_pfm_map(p)?,
        }))
    }

    /// Loads the non-occluded mask and checks it has the given (ground-truth) size.
    pub fn load_noc_mask(&self, width: usize, height: usize) -> Result<Option<Vec<bool>>> {
        let Some(m) = &self.noc_mask else { return Ok(None) };
        let (w, h, v) = m.load()?;
        if (w, h) != (width, height) {
            return Err(Error::Image {
                path: m.path().to_path_buf(),
                message: format!("non-occluded mask is {w}x{h} but the ground truth is {width}x{height}"),
            });
        }
        Ok(Some(v))
    }
}

/// A discovered dataset.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Dataset {
    pub layout: Layout,
    pub root: PathBuf,
    pub pairs: Vec<Pair>,
}

fn ds_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Dataset { path: path.to_path_buf(), message: message.into() }
}

fn io_err(path: &Path, source: std::io::Error) -> Error {
    Error::Io { path: path.to_path_buf(), source }
}

/// What auto-detection looks for, for error messages.
pub const LOOKED_FOR: &str = "a list file (lines of 'left right [gt]'); KITTI 2012 (colored_0/ and colored_1/, \
or under training/); KITTI 2015 (image_2/ and image_3/, or under training/); Middlebury 2014 or ETH3D \
(scene folders with im0.png and im1.png); SceneFlow (frames_cleanpass/ or frames_finalpass/ next to disparity/)";

/// Finds the pairs of a dataset; `layout` `None` detects it ([`detect_layout`]). Fails when
/// the path does not exist, no layout matches, or the layout matches but holds no pair.
pub fn discover(path: impl AsRef<Path>, layout: Option<Layout>) -> Result<Dataset> {
    let path = path.as_ref();
    if !path.exists() {
        return Err(ds_err(path, "no such file or folder"));
    }
    let layout = match layout {
        Some(l) => l,
        None => detect_layout(path)?,
    };
    let pairs = match layout {
        Layout::List => read_list_file(path)?,
        Layout::Kitti2012 => discover_kitti(path, &KITTI2012)?,
        Layout::Kitti2015 => discover_kitti(path, &KITTI2015)?,
        Layout::Middlebury2014 | Layout::Eth3d => discover_scenes(path)?,
        Layout::SceneFlow => discover_sceneflow(path)?,
    };
    if pairs.is_empty() {
        return Err(ds_err(path, format!("no stereo pairs found for the {layout} layout ({})", describe(layout))));
    }
    Ok(Dataset { layout, root: path.to_path_buf(), pairs })
}

fn describe(layout: Layout) -> &'static str {
    match layout {
        Layout::Kitti2012 => "looked for colored_0/*_10.png with colored_1/, in the folder or its training/",
        Layout::Kitti2015 => "looked for image_2/*_10.png with image_3/, in the folder or its training/",
        Layout::Middlebury2014 | Layout::Eth3d => "looked for folders holding im0.png and im1.png",
        Layout::SceneFlow => "looked for frames_cleanpass/ or frames_finalpass/ with disparity/, and left/*.png with right/",
        Layout::List => "the list file has no pair lines",
    }
}

/// Recognises a dataset layout from a folder's contents (a regular file is a list file).
pub fn detect_layout(path: impl AsRef<Path>) -> Result<Layout> {
    let path = path.as_ref();
    if path.is_file() {
        return Ok(Layout::List);
    }
    if !path.is_dir() {
        return Err(ds_err(path, "no such file or folder"));
    }
    if kitti_base(path, &KITTI2012).is_some() {
        return Ok(Layout::Kitti2012);
    }
    if kitti_base(path, &KITTI2015).is_some() {
        return Ok(Layout::Kitti2015);
    }
    if !sceneflow_roots(path).is_empty() {
        return Ok(Layout::SceneFlow);
    }
    let scenes = scene_dirs(path)?;
    if !scenes.is_empty() {
        return Ok(if looks_like_eth3d(path, &scenes) { Layout::Eth3d } else { Layout::Middlebury2014 });
    }
    Err(ds_err(path, format!("no stereo dataset layout recognised; looked for {LOOKED_FOR}")))
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| io_err(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    v.sort();
    Ok(v)
}

fn file_name(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

fn existing(p: PathBuf) -> Option<PathBuf> {
    p.is_file().then_some(p)
}

// ---------------------------------------------------------------------------------- KITTI

struct KittiSpec {
    left: &'static str,
    right: &'static str,
    occ: &'static str,
    noc: &'static str,
    calib: &'static str,
    p_left: &'static str,
    p_right: &'static str,
}

const KITTI2012: KittiSpec = KittiSpec {
    left: "colored_0",
    right: "colored_1",
    occ: "disp_occ",
    noc: "disp_noc",
    calib: "calib",
    p_left: "P2",
    p_right: "P3",
};

const KITTI2015: KittiSpec = KittiSpec {
    left: "image_2",
    right: "image_3",
    occ: "disp_occ_0",
    noc: "disp_noc_0",
    calib: "calib_cam_to_cam",
    p_left: "P_rect_02",
    p_right: "P_rect_03",
};

/// The folder holding the image folders: `root` or `root/training`.
fn kitti_base(root: &Path, spec: &KittiSpec) -> Option<PathBuf> {
    [root.to_path_buf(), root.join("training")]
        .into_iter()
        .find(|b| b.join(spec.left).is_dir() && b.join(spec.right).is_dir())
}

fn discover_kitti(root: &Path, spec: &KittiSpec) -> Result<Vec<Pair>> {
    let Some(base) = kitti_base(root, spec) else {
        return Err(ds_err(
            root,
            format!("not a KITTI folder: no {}/ and {}/ here or under training/", spec.left, spec.right),
        ));
    };
    let mut pairs = Vec::new();
    for left in sorted_entries(&base.join(spec.left))? {
        let fname = file_name(&left);
        if !fname.ends_with("_10.png") || !left.is_file() {
            continue;
        }
        let right = base.join(spec.right).join(&fname);
        if !right.is_file() {
            return Err(ds_err(&right, format!("right image missing for {}", left.display())));
        }
        let stem = fname.trim_end_matches(".png").to_string();
        let frame = stem.trim_end_matches("_10");
        let calib = existing(base.join(spec.calib).join(format!("{frame}.txt")))
            .and_then(|p| std::fs::read_to_string(p).ok())
            .and_then(|t| parse_kitti_calib(&t, spec.p_left, spec.p_right));
        pairs.push(Pair {
            name: stem,
            left,
            right,
            gt: existing(base.join(spec.occ).join(&fname)),
            gt_kind: GtKind::Kitti16,
            noc_mask: existing(base.join(spec.noc).join(&fname)).map(NocMask::KittiDisparity),
            calib,
        });
    }
    Ok(pairs)
}

/// Parses a KITTI calibration file: the left and right 3x4 projection rows named `p_left`
/// and `p_right` (e.g. `P2:` / `P3:` in KITTI 2012, `P_rect_02:` / `P_rect_03:` in KITTI
/// 2015) give focal = P[0][0], principal point (P[0][2], P[1][2]) and
/// baseline = (P_left[0][3] - P_right[0][3]) / focal.
pub fn parse_kitti_calib(text: &str, p_left: &str, p_right: &str) -> Option<Camera> {
    let row = |key: &str| -> Option<Vec<f64>> {
        text.lines().find_map(|l| {
            let (k, v) = l.split_once(':')?;
            if k.trim() != key {
                return None;
            }
            let vals: Vec<f64> = v.split_whitespace().filter_map(|t| t.parse().ok()).collect();
            (vals.len() == 12).then_some(vals)
        })
    };
    let (pl, pr) = (row(p_left)?, row(p_right)?);
    let f = pl[0];
    if f <= 0.0 {
        return None;
    }
    let baseline = (pl[3] - pr[3]) / f;
    if baseline <= 0.0 {
        return None;
    }
    Some(Camera { focal_px: f as f32, baseline_m: baseline as f32, cx: Some(pl[2] as f32), cy: Some(pl[6] as f32), doffs: 0.0 })
}

// ---------------------------------------------------------------------- Middlebury, ETH3D

fn is_scene(dir: &Path) -> bool {
    dir.join("im0.png").is_file() && dir.join("im1.png").is_file()
}

/// Scene folders: `root` itself, or folders up to three levels below it.
fn scene_dirs(root: &Path) -> Result<Vec<PathBuf>> {
    if is_scene(root) {
        return Ok(vec![root.to_path_buf()]);
    }
    let mut out = Vec::new();
    fn walk(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<()> {
        for e in sorted_entries(dir)? {
            if !e.is_dir() {
                continue;
            }
            if is_scene(&e) {
                out.push(e);
            } else if depth > 1 {
                walk(&e, depth - 1, out)?;
            }
        }
        Ok(())
    }
    walk(root, 3, &mut out)?;
    Ok(out)
}

fn looks_like_eth3d(root: &Path, scenes: &[PathBuf]) -> bool {
    let abs = std::fs::canonicalize(root).unwrap_or_else(|_| root.to_path_buf());
    let named = abs.components().any(|c| {
        let s = c.as_os_str().to_string_lossy().to_ascii_lowercase();
        s.contains("eth3d") || s.contains("two_view")
    });
    if named {
        return true;
    }
    // Middlebury-only files
    if scenes.iter().any(|s| s.join("im1E.png").exists() || s.join("im1L.png").exists()) {
        return false;
    }
    // ETH3D scene names: lower-case words, '_', a number and 'l' or 's' (delivery_area_1l)
    scenes.iter().all(|s| {
        let n = file_name(s);
        let Some((head, tail)) = n.rsplit_once('_') else { return false };
        let (num, kind) = tail.split_at(tail.len().saturating_sub(1));
        !head.is_empty()
            && head.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
            && !num.is_empty()
            && num.chars().all(|c| c.is_ascii_digit())
            && (kind == "l" || kind == "s")
    })
}

fn discover_scenes(root: &Path) -> Result<Vec<Pair>> {
    let mut pairs = Vec::new();
    for dir in scene_dirs(root)? {
        let name = match dir.strip_prefix(root) {
            Ok(rel) if !rel.as_os_str().is_empty() => rel.to_string_lossy().replace('\\', "/"),
            _ => file_name(&dir),
        };
        let calib = existing(dir.join("calib.txt"))
            .and_then(|p| std::fs::read_to_string(p).ok())
            .and_then(|t| parse_middlebury_calib(&t));
        pairs.push(Pair {
            name,
            left: dir.join("im0.png"),
            right: dir.join("im1.png"),
            gt: existing(dir.join("disp0GT.pfm")).or_else(|| existing(dir.join("disp0.pfm"))),
            gt_kind: GtKind::Pfm,
            noc_mask: existing(dir.join("mask0nocc.png")).map(NocMask::Png255),
            calib,
        });
    }
    Ok(pairs)
}

/// Parses a Middlebury / ETH3D `calib.txt`: `cam0=[f 0 cx; 0 f cy; 0 0 1]`, `doffs=` (px,
/// default 0) and `baseline=` (millimetres), through
/// [`crate::io::calib::parse_middlebury_calib`]; `None` when it is not usable.
pub fn parse_middlebury_calib(text: &str) -> Option<Camera> {
    crate::io::calib::parse_middlebury_calib(text).ok().map(|c| c.stereo_camera())
}

// ------------------------------------------------------------------------------ SceneFlow

/// (image root, disparity root) of a SceneFlow tree at `dir`.
fn sceneflow_root(dir: &Path) -> Option<(PathBuf, PathBuf)> {
    let disp = dir.join("disparity");
    if !disp.is_dir() {
        return None;
    }
    ["frames_cleanpass", "frames_finalpass"]
        .iter()
        .map(|n| dir.join(n))
        .find(|p| p.is_dir())
        .map(|p| (p, disp))
}

/// SceneFlow trees at `root` or, failing that, in its immediate sub-folders.
fn sceneflow_roots(root: &Path) -> Vec<(String, PathBuf, PathBuf)> {
    if let Some((i, d)) = sceneflow_root(root) {
        return vec![(String::new(), i, d)];
    }
    let Ok(entries) = sorted_entries(root) else { return Vec::new() };
    entries
        .into_iter()
        .filter(|e| e.is_dir())
        .filter_map(|e| sceneflow_root(&e).map(|(i, d)| (file_name(&e), i, d)))
        .collect()
}

fn discover_sceneflow(root: &Path) -> Result<Vec<Pair>> {
    let roots = sceneflow_roots(root);
    if roots.is_empty() {
        return Err(ds_err(root, format!("not a SceneFlow folder: {}", describe(Layout::SceneFlow))));
    }
    let mut pairs = Vec::new();
    for (prefix, images, disp) in roots {
        let mut lefts = Vec::new();
        collect_left_dirs(&images, &mut lefts)?;
        for left_dir in lefts {
            let right_dir = left_dir.with_file_name("right");
            let rel_dir = left_dir.strip_prefix(&images).unwrap_or(&left_dir).to_path_buf();
            for left in sorted_entries(&left_dir)? {
                let is_png = left.extension().is_some_and(|e| e.eq_ignore_ascii_case("png"));
                if !is_png || !left.is_file() {
                    continue;
                }
                let fname = file_name(&left);
                let right = right_dir.join(&fname);
                if !right.is_file() {
                    return Err(ds_err(&right, format!("right image missing for {}", left.display())));
                }
                let gt = existing(disp.join(&rel_dir).join(&fname).with_extension("pfm"));
                // name: subset / path without the "left" folder / frame
                let mut parts: Vec<String> = Vec::new();
                if !prefix.is_empty() {
                    parts.push(prefix.clone());
                }
                if let Some(parent) = rel_dir.parent() {
                    parts.extend(parent.components().map(|c| c.as_os_str().to_string_lossy().into_owned()));
                }
                parts.push(left.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default());
                pairs.push(Pair {
                    name: parts.join("/"),
                    left,
                    right,
                    gt,
                    gt_kind: GtKind::Pfm,
                    noc_mask: None,
                    calib: None,
                });
            }
        }
    }
    pairs.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(pairs)
}

/// Every folder named `left` below `dir` that has a sibling `right`.
fn collect_left_dirs(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    for e in sorted_entries(dir)? {
        if !e.is_dir() {
            continue;
        }
        if file_name(&e) == "left" && e.with_file_name("right").is_dir() {
            out.push(e);
        } else {
            collect_left_dirs(&e, out)?;
        }
    }
    Ok(())
}

// ------------------------------------------------------------------------------ list file

/// Reads a list file (see the module doc). Every named file must exist; errors give the
/// line number.
pub fn read_list_file(path: impl AsRef<Path>) -> Result<Vec<Pair>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let resolve = |t: &str| {
        let p = Path::new(t);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        }
    };
    let mut pairs = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let lineno = i + 1;
        let tokens: Vec<&str> = line.split_whitespace().take_while(|t| !t.starts_with('#')).collect();
        if tokens.is_empty() {
            continue;
        }
        if tokens.len() < 2 || tokens.len() > 3 {
            return Err(ds_err(
                path,
                format!("line {lineno}: expected 'left right [gt]', found {} field(s)", tokens.len()),
            ));
        }
        let (left, right) = (resolve(tokens[0]), resolve(tokens[1]));
        let gt = tokens.get(2).map(|t| resolve(t));
        for (what, p) in [("left image", Some(&left)), ("right image", Some(&right)), ("ground truth", gt.as_ref())] {
            if let Some(p) = p {
                if !p.is_file() {
                    return Err(ds_err(path, format!("line {lineno}: {what} '{}' does not exist", p.display())));
                }
            }
        }
        let gt_kind = match &gt {
            Some(g) if g.extension().is_some_and(|e| e.eq_ignore_ascii_case("pfm")) => GtKind::Pfm,
            _ => GtKind::Kitti16,
        };
        let name = Path::new(tokens[0]).with_extension("").to_string_lossy().replace('\\', "/");
        pairs.push(Pair { name, left, right, gt, gt_kind, noc_mask: None, calib: None });
    }
    Ok(pairs)
}
