//! Sequence writers: a TUM RGB-D folder ([`write_sequence`]) and a stereo video folder
//! ([`write_stereo_sequence`]), each with its ground-truth mesh and `synthetic.json`.

use drnet_wgpu::error::{Error, Result};
use drnet_wgpu::fusion::camera::{write_camera_file, CameraFile, Intrinsics, DEFAULT_DEPTH_SCALE};
use drnet_wgpu::fusion::rgbd::{format_frame_list, write_depth_png};
use drnet_wgpu::fusion::trajectory::{write_tum, StampedPose};
use drnet_wgpu::io::{write_bytes_atomic, write_mesh_ply, write_rgb8_png, PlyFormat, RgbImage};
use serde::Serialize;
use std::path::Path;

use crate::render::StereoRender;
use crate::scene::Scene;


// -------------------------------------------------------------------------------- writing

/// What [`write_sequence`] wrote (also saved as `synthetic.json` in the folder).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SequenceInfo {
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub depth_scale: f64,
    pub objects: Vec<String>,
    /// The ground-truth mesh file, in the folder.
    pub gt_mesh: String,
    pub gt_triangles: usize,
    /// Distance bound between the GT mesh and the true surface (metres).
    pub gt_error_bound_m: f64,
    /// Camera-to-object distances over the sequence (metres: nearest and farthest hit).
    pub depth_min_m: f64,
    pub depth_max_m: f64,
    /// Share of pixels with depth, over all frames.
    pub valid_fraction: f64,
}

/// Renders `poses` of `scene` with `k` and writes a TUM RGB-D folder at `dir` (created if
/// needed) with the GT mesh tessellated within `tolerance` metres (see the module doc).
/// `progress` is called after each frame with (done, total).
pub fn write_sequence(
    dir: impl AsRef<Path>,
    scene: &Scene,
    k: &Intrinsics,
    poses: &[StampedPose],
    depth_scale: f64,
    tolerance: f64,
    mut progress: impl FnMut(usize, usize),
) -> Result<SequenceInfo> {
    let dir = dir.as_ref();
    k.validate()?;
    scene.validate()?;
    if poses.is_empty() {
        return Err(Error::InvalidArgument("a sequence needs at least one pose".into()));
    }
    let io = |p: &Path, e: std::io::Error| Error::Io { path: p.to_path_buf(), source: e };
    for sub in ["rgb", "depth"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| io(&dir.join(sub), e))?;
    }
    let gt = scene.ground_truth_mesh(tolerance, 0.05)?;
    write_mesh_ply(dir.join("gt_mesh.ply"), &gt.mesh, PlyFormat::BinaryLittleEndian)?;
    let (mut rgb_list, mut depth_list) = (Vec::new(), Vec::new());
    let (mut zmin, mut zmax, mut valid) = (f64::INFINITY, 0.0f64, 0usize);
    for (i, sp) in poses.iter().enumerate() {
        let view = scene.render(k, &sp.pose);
        for &z in &view.depth.data {
            if z > 0.0 {
                zmin = zmin.min(z as f64);
                zmax = zmax.max(z as f64);
                valid += 1;
            }
        }
        let name = format!("{:.6}.png", sp.timestamp);
        let rgb8: Vec<u8> = view.color.data.iter().map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8).collect();
        write_rgb8_png(dir.join("rgb").join(&name), view.color.width, view.color.height, &rgb8)?;
        write_depth_png(dir.join("depth").join(&name), &view.depth, depth_scale)?;
        rgb_list.push((sp.timestamp, format!("rgb/{name}")));
        depth_list.push((sp.timestamp, format!("depth/{name}")));
        progress(i + 1, poses.len());
    }
    write_bytes_atomic(&dir.join("rgb.txt"), format_frame_list("colour images (synthetic)", &rgb_list).as_bytes())?;
    write_bytes_atomic(&dir.join("depth.txt"), format_frame_list(&format!("depth images (synthetic), 16-bit, {depth_scale} per metre"), &depth_list).as_bytes())?;
    write_tum(dir.join("groundtruth.txt"), poses)?;
    write_camera_file(dir.join("camera.txt"), &CameraFile { intrinsics: *k, depth_scale, baseline: None })?;
    let info = SequenceInfo {
        frames: poses.len(),
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        depth_scale,
        objects: scene.objects.iter().map(|o| o.name.clone()).collect(),
        gt_mesh: "gt_mesh.ply".into(),
        gt_triangles: gt.mesh.triangle_count(),
        gt_error_bound_m: gt.error_bound,
        depth_min_m: if zmin.is_finite() { zmin } else { 0.0 },
        depth_max_m: zmax,
        valid_fraction: valid as f64 / (poses.len() as f64 * k.width as f64 * k.height as f64),
    };
    let json = serde_json::to_string_pretty(&info).map_err(|e| Error::InvalidArgument(format!("synthetic.json: {e}")))?;
    write_bytes_atomic(&dir.join("synthetic.json"), format!("{json}\n").as_bytes())?;
    Ok(info)
}

/// What [`write_stereo_sequence`] wrote (also `synthetic.json` in the folder).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StereoSequenceInfo {
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub baseline_m: f64,
    pub render: StereoRender,
    pub objects: Vec<String>,
    pub gt_mesh: String,
    pub gt_triangles: usize,
    pub gt_error_bound_m: f64,
    /// Depth and disparity over all frames' hit pixels: smallest, largest, and the 1st / 99th
    /// percentiles.
    pub depth_m: [f64; 4],
    pub disparity_px: [f64; 4],
    /// Share of the hit pixels occluded in the right view (or outside it).
    pub occluded_fraction: f64,
    /// Share of pixels with a hit.
    pub valid_fraction: f64,
}

/// Renders `poses` of `scene` as a rectified stereo video with intrinsics `k` and `baseline`
/// and writes the folder `drnet-wgpu reconstruct` reads ([`drnet_wgpu::fusion::sequence`]):
/// `left/` and `right/` (8-bit PNG, `NNNNNN.png`), `camera.txt` (with the baseline), `poses.txt` (TUM, the
/// left camera), and the ground truth: `gt/depth/NNNNNN.pfm` (z in metres, inf where nothing
/// is hit), `gt/disparity/NNNNNN.pfm` (pixels, inf where none), `gt/occlusion/NNNNNN.png` (255
/// where the right camera does not see the point), `gt/normal/NNNNNN.pfm` (camera-frame unit
/// normals, 3 channels, NaN where none), `gt_mesh.ply` (tessellated within `tolerance` metres)
/// and `synthetic.json`. `progress(done, total)` after each frame.
#[allow(clippy::too_many_arguments)]
pub fn write_stereo_sequence(
    dir: impl AsRef<Path>,
    scene: &Scene,
    k: &Intrinsics,
    baseline: f64,
    poses: &[StampedPose],
    opts: &StereoRender,
    tolerance: f64,
    mut progress: impl FnMut(usize, usize),
) -> Result<StereoSequenceInfo> {
    use drnet_wgpu::io::disparity::{write_pfm, PfmImage};
    let dir = dir.as_ref();
    k.validate()?;
    scene.validate()?;
    if poses.is_empty() {
        return Err(Error::InvalidArgument("a sequence needs at least one pose".into()));
    }
    if !(baseline.is_finite() && baseline > 0.0) {
        return Err(Error::InvalidArgument(format!("baseline {baseline}: must be positive")));
    }
    let io = |p: &Path, e: std::io::Error| Error::Io { path: p.to_path_buf(), source: e };
    for sub in ["left", "right", "gt/depth", "gt/disparity", "gt/occlusion", "gt/normal"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| io(&dir.join(sub), e))?;
    }
    let gt = scene.ground_truth_mesh(tolerance, 0.05)?;
    write_mesh_ply(dir.join("gt_mesh.ply"), &gt.mesh, PlyFormat::BinaryLittleEndian)?;
    let (w, h) = (k.width as usize, k.height as usize);
    let (mut depths, mut disps) = (Vec::new(), Vec::new());
    let mut occluded = 0usize;
    let to8 = |img: &RgbImage| -> Vec<u8> { img.data.iter().map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8).collect() };
    let inf_for_zero = |v: &[f32]| -> Vec<f32> { v.iter().map(|&x| if x > 0.0 { x } else { f32::INFINITY }).collect() };
    for (i, sp) in poses.iter().enumerate() {
        let f = scene.render_stereo(k, baseline, &sp.pose, opts, i as u64);
        let name = format!("{i:06}");
        write_rgb8_png(dir.join("left").join(format!("{name}.png")), w, h, &to8(&f.left.color))?;
        write_rgb8_png(dir.join("right").join(format!("{name}.png")), w, h, &to8(&f.right))?;
        let pfm = |data: Vec<f32>, channels| PfmImage { width: w, height: h, channels, data };
        write_pfm(dir.join("gt/depth").join(format!("{name}.pfm")), &pfm(inf_for_zero(&f.left.depth.data), 1))?;
        write_pfm(dir.join("gt/disparity").join(format!("{name}.pfm")), &pfm(inf_for_zero(&f.disparity.data), 1))?;
        write_pfm(dir.join("gt/normal").join(format!("{name}.pfm")), &pfm(f.left.normal.iter().flatten().copied().collect(), 3))?;
        let occ: Vec<u8> = f.occlusion.iter().flat_map(|&o| [o * 255; 3]).collect();
        write_rgb8_png(dir.join("gt/occlusion").join(format!("{name}.png")), w, h, &occ)?;
        for (j, &z) in f.left.depth.data.iter().enumerate() {
            if z > 0.0 {
                depths.push(z as f64);
                disps.push(f.disparity.data[j] as f64);
                occluded += f.occlusion[j] as usize;
            }
        }
        progress(i + 1, poses.len());
    }
    write_tum(dir.join("poses.txt"), poses)?;
    write_camera_file(dir.join("camera.txt"), &CameraFile { intrinsics: *k, depth_scale: DEFAULT_DEPTH_SCALE, baseline: Some(baseline) })?;
    let stats = |v: &mut Vec<f64>| -> [f64; 4] {
        if v.is_empty() {
            return [0.0; 4];
        }
        v.sort_by(f64::total_cmp);
        let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
        [v[0], v[v.len() - 1], q(0.01), q(0.99)]
    };
    let hits = depths.len();
    let info = StereoSequenceInfo {
        frames: poses.len(),
        width: k.width,
        height: k.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        baseline_m: baseline,
        render: *opts,
        objects: scene.objects.iter().map(|o| o.name.clone()).collect(),
        gt_mesh: "gt_mesh.ply".into(),
        gt_triangles: gt.mesh.triangle_count(),
        gt_error_bound_m: gt.error_bound,
        depth_m: stats(&mut depths),
        disparity_px: stats(&mut disps),
        occluded_fraction: occluded as f64 / hits.max(1) as f64,
        valid_fraction: hits as f64 / (poses.len() * w * h) as f64,
    };
    let json = serde_json::to_string_pretty(&info).map_err(|e| Error::InvalidArgument(format!("synthetic.json: {e}")))?;
    write_bytes_atomic(&dir.join("synthetic.json"), format!("{json}\n").as_bytes())?;
    Ok(info)
}
