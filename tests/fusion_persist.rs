//! Volume files (`fusion::volume::persist`) and reconstruction checkpoints: a saved volume loads
//! bit for bit and fuses the next frames exactly as the volume it was saved from (bit-equal
//! voxels, raycast and mesh: no tolerance, since the file holds the device's bits and the
//! kernels then do the same arithmetic on the same values); the file is the documented
//! safetensors layout; every truncation and every single-bit flip of a file is an error with a
//! message, never a panic or a wrong volume; a reconstruction saved half way and resumed ends
//! with the frames, trajectory and mesh of the uninterrupted one.

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use drnet_wgpu::fusion::reconstruction::{Poses, Reconstruction, ReconstructionParams};
use drnet_wgpu::fusion::trajectory::StampedPose;
use drnet_wgpu::fusion::volume::{BlockData, VolumeFile};
use drnet_wgpu::fusion::{DepthFrame, HostVolume, MeshParams, Voxel, Volume};
use drnet_wgpu::Gpu;
use rand::{rngs::SmallRng, Rng, SeedableRng};

mod common;
use common::fusion::*;

fn device() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| Arc::new(Gpu::from_env().expect("tests need a wgpu adapter"))).clone()
}

fn dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("persist-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Frame `i` of the analytic scene on [`arc_poses`] (cycled, shifted a little each cycle),
/// with seeded depth noise (up to 1 mm) and colour.
fn frame(i: usize, k: &drnet_wgpu::fusion::Intrinsics) -> (Vec<f32>, Vec<[f32; 3]>, drnet_wgpu::fusion::Pose) {
    let arc = arc_poses();
    let mut pose = arc[i % arc.len()];
    pose.t[0] += 0.01 * (i / arc.len()) as f64;
    let view = render(&analytic_scene(), k, &pose);
    let mut rng = SmallRng::seed_from_u64(i as u64);
    let depth = view.depth.iter().map(|&d| if d > 0.0 { d + rng.gen_range(-1e-3f32..1e-3) } else { 0.0 }).collect();
    (depth, view.color, pose)
}

fn fuse(volume: &mut Volume, frames: std::ops::Range<usize>, k: &drnet_wgpu::fusion::Intrinsics) -> Vec<StampedPose> {
    let mut traj = Vec::new();
    for i in frames {
        let (depth, color, pose) = frame(i, k);
        let r = volume.integrate(&DepthFrame { depth: &depth, color: Some(&color), confidence: None }, k, &pose).unwrap();
        assert_eq!(r.refused, 0);
        traj.push(StampedPose { timestamp: i as f64 / 30.0, pose });
    }
    traj
}

/// Bit-equal block data (f32 compared as bits).
fn assert_same_blocks(a: &BlockData, b: &BlockData, what: &str) {
    assert_eq!(a.keys, b.keys, "{what}: block keys");
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert!(bits(&a.tsdf) == bits(&b.tsdf), "{what}: tsdf");
    assert!(bits(&a.weight) == bits(&b.weight), "{what}: weight");
    assert!(a.color == b.color, "{what}: colour");
}

#[test]
fn a_saved_volume_loads_bit_for_bit_and_fuses_on_as_the_original() {
    let gpu = device();
    let k = camera(96, 72, 80.0);
    let p = params(0.02, 0.08, 4096);
    let d = dir("roundtrip");
    let mut original = Volume::new(gpu.clone(), p).unwrap();
    let traj = fuse(&mut original, 0..4, &k);
    let path = d.join("v.safetensors");
    original.save(&path, &traj).unwrap();
    let (mut loaded, loaded_traj) = Volume::load(gpu.clone(), &path, None).unwrap();
    assert_eq!(loaded_traj, traj, "the trajectory's f64 bits");
    assert_eq!(*loaded.params(), p);
    assert_eq!(loaded.block_count(), original.block_count());
    let before = original.read_blocks().unwrap();
    assert!(before.len() > 100 && before.weight.iter().any(|&w| w > 1.0), "{} blocks", before.len());
    assert_same_blocks(&before, &loaded.read_blocks().unwrap(), "loaded");
    // the next frames into both, and all of them into a third volume from the start
    fuse(&mut original, 4..8, &k);
    fuse(&mut loaded, 4..8, &k);
    let mut whole = Volume::new(gpu.clone(), p).unwrap();
    fuse(&mut whole, 0..8, &k);
    let after = original.read_blocks().unwrap();
    assert!(after.len() > before.len());
    assert_same_blocks(&after, &loaded.read_blocks().unwrap(), "loaded, then fused on");
    assert_same_blocks(&after, &whole.read_blocks().unwrap(), "fused whole");
    let view = arc_poses()[1];
    let (ra, rb) = (original.raycast(&k, &view).unwrap(), loaded.raycast(&k, &view).unwrap());
    let bits = |m: &drnet_wgpu::fusion::RaycastMaps| m.depth.iter().chain(m.vertices.iter().flatten()).chain(m.normals.iter().flatten()).chain(m.colors.iter().flatten()).map(|v| v.to_bits()).collect::<Vec<_>>();
    assert!(bits(&ra) == bits(&rb), "raycast");
    let (ma, mb) = (original.extract_mesh(&MeshParams::default()).unwrap(), loaded.extract_mesh(&MeshParams::default()).unwrap());
    assert!(ma.positions == mb.positions && ma.triangles == mb.triangles && ma.colors == mb.colors, "mesh");
    // a larger budget holds the same volume; one under its blocks is an error
    let (bigger, _) = Volume::load(gpu.clone(), &path, Some(8192)).unwrap();
    assert_same_blocks(&before, &bigger.read_blocks().unwrap(), "loaded into a larger budget");
    let e = Volume::load(gpu.clone(), &path, Some(10)).err().expect("a budget under the file's blocks").to_string();
    assert!(e.contains("v.safetensors") && e.contains("budget"), "{e}");
    println!("{} blocks, {} bytes of file for {} of voxels", before.len(), std::fs::metadata(&path).unwrap().len(), before.bytes());
}

#[test]
fn a_volume_file_is_the_documented_safetensors() {
    let mut host = HostVolume::new(params(0.05, 0.2, 64)).unwrap();
    host.allocate_blocks([[-2, 0, 5], [0, 0, 0], [1, -3, 2]]);
    host.fill_with(|p| Voxel { tsdf: (p[0] - 0.1).clamp(-0.2, 0.2) / 0.2, weight: 1.0 + p[1].abs(), color: [0.2, 0.4, 0.6] });
    let blocks = BlockData::from_host(&host);
    let traj = vec![StampedPose { timestamp: 1.5, pose: look_at([0.1, 0.2, -1.0], [0.0, 0.0, 0.0]) }];
    let file = VolumeFile { params: *host.params(), blocks: blocks.clone(), trajectory: traj.clone(), extra: Default::default() };
    let d = dir("layout");
    let path = d.join("v.safetensors");
    file.write(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = meta.metadata().clone().unwrap();
    assert_eq!(meta["format"], "drnet-wgpu volume");
    assert_eq!(meta["version"], "1");
    assert_eq!(meta["voxel_size"], "0.05");
    assert_eq!(meta["block_budget"], "64");
    assert!(meta["checksum"].starts_with("crc32:") && meta["checksum"].len() == 14, "{}", meta["checksum"]);
    let t = |n: &str| st.tensor(n).unwrap();
    assert_eq!((t("keys").dtype(), t("keys").shape()), (safetensors::Dtype::I32, &[3usize, 3][..]));
    let keys: Vec<i32> = bytemuck::pod_collect_to_vec(t("keys").data());
    assert_eq!(keys, vec![-2, 0, 5, 0, 0, 0, 1, -3, 2], "sorted");
    assert_eq!((t("tsdf").dtype(), t("tsdf").shape()), (safetensors::Dtype::F32, &[3usize, 8, 8, 8][..]));
    assert_eq!((t("color").dtype(), t("color").shape()), (safetensors::Dtype::U8, &[3usize, 8, 8, 8, 4][..]));
    assert_eq!((t("trajectory").dtype(), t("trajectory").shape()), (safetensors::Dtype::F64, &[1usize, 13][..]));
    // voxel [z, y, x] = (1, 2, 3) of the first block, (-2, 0, 5): world ((8 * -2 + 3) v, ...)
    let tsdf: Vec<f32> = bytemuck::pod_collect_to_vec(t("tsdf").data());
    let g = [-16 + 3, 2, 40 + 1];
    assert_eq!(tsdf[64 + 2 * 8 + 3], host.voxel(g).unwrap().tsdf);
    let rgba = &t("color").data()[4 * (64 + 2 * 8 + 3)..][..4];
    assert_eq!(rgba, [51, 102, 153, 255]);
    let row: Vec<f64> = bytemuck::pod_collect_to_vec(t("trajectory").data());
    assert_eq!(row[0], 1.5);
    assert_eq!([row[4], row[8], row[12]], traj[0].pose.t);
    // and it reads back as written, to the same host volume
    let back = VolumeFile::read(&path).unwrap();
    assert_eq!(back, file);
    let h2 = back.blocks.to_host(back.params).unwrap();
    for k in host.block_coords() {
        assert_eq!(h2.block(k).unwrap().voxels.map(|v| (v.tsdf, v.weight)), host.block(k).unwrap().voxels.map(|v| (v.tsdf, v.weight)));
    }
}

/// A small file: one block, two poses, a table and a string: every truncation and every
/// single-bit flip of it is an error naming the file, never a panic or a volume.
#[test]
fn every_truncation_and_bit_flip_of_a_volume_file_is_an_error() {
    let mut host = HostVolume::new(params(0.05, 0.2, 16)).unwrap();
    host.allocate_blocks([[1, 2, 3]]);
    host.fill_with(|p| Voxel { tsdf: (p[2] - 0.15).clamp(-0.2, 0.2) / 0.2, weight: 2.0, color: [0.9, 0.1, 0.5] });
    let pose = look_at([0.0, 0.0, -1.0], [0.0, 0.0, 0.0]);
    let mut file = VolumeFile {
        params: *host.params(),
        blocks: BlockData::from_host(&host),
        trajectory: vec![StampedPose { timestamp: 0.0, pose }, StampedPose { timestamp: 0.5, pose }],
        extra: Default::default(),
    };
    file.extra.text.insert("run".into(), "a test".into());
    file.extra.tables.insert("frames".into(), (2, vec![1.0, 2.0, 3.0, 4.0]));
    let d = dir("flips");
    let path = d.join("v.safetensors");
    file.write(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(VolumeFile::parse(&bytes, &path).unwrap(), file);
    let check = |b: &[u8], what: &str| {
        let r = std::panic::catch_unwind(|| VolumeFile::parse(b, &path));
        match r {
            Ok(Err(e)) => assert!(e.to_string().contains("v.safetensors"), "{what}: {e}"),
            Ok(Ok(_)) => panic!("{what}: read as a volume"),
            Err(_) => panic!("{what}: panicked"),
        }
    };
    for n in 0..bytes.len() {
        check(&bytes[..n], &format!("truncated to {n} bytes"));
    }
    let mut b = bytes.clone();
    for i in 0..bytes.len() {
        for bit in 0..8 {
            b[i] ^= 1 << bit;
            check(&b, &format!("bit {bit} of byte {i} flipped"));
            b[i] ^= 1 << bit;
        }
    }
    println!("{} truncations and {} bit flips of a {}-byte file: all errors", bytes.len(), 8 * bytes.len(), bytes.len());
    // the messages a user sees
    let msg = |b: &[u8]| VolumeFile::parse(b, &path).err().unwrap().to_string();
    assert!(msg(&bytes[..bytes.len() / 2]).contains("truncated"));
    let mut c = bytes.clone();
    let last = c.len() - 1;
    c[last] ^= 1;
    assert!(msg(&c).contains("checksum"), "{}", msg(&c));
    let at = bytes.windows(13).position(|w| w == b"\"version\":\"1\"").expect("the version in the header");
    let mut newer = bytes.clone();
    newer[at + 11] = b'2';
    assert!(msg(&newer).contains("newer"), "{}", msg(&newer));
    let weights = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_refine.weights.safetensors")).unwrap();
    assert!(msg(&weights).contains("not a drnet-wgpu volume file"), "{}", msg(&weights));
    assert!(VolumeFile::read(&d.join("missing")).err().unwrap().to_string().contains("missing"));
}

/// A reconstruction (RGB-D frames, tracked) saved after half its frames and resumed in a new
/// `Reconstruction` ends with the same frames (poses, tracking reports, fusion reports: the
/// f64 bits), trajectory and mesh as the one that ran through.
#[test]
fn a_resumed_reconstruction_ends_as_the_uninterrupted_one() {
    let gpu = device();
    let d = dir("resume");
    let seq = d.join("seq");
    let k = drnet_synthetic::default_intrinsics(96, 72);
    let poses = drnet_synthetic::room_path(0.1).steady().poses(8, 30.0, 0.0).unwrap();
    drnet_synthetic::write_sequence(&seq, &drnet_synthetic::room_scene(), &k, &poses, 5000.0, 2e-4, |_, _| {}).unwrap();
    let input = drnet_wgpu::fusion::Input::rgbd(&seq, &Default::default()).unwrap();
    let rp = ReconstructionParams::for_rgbd(params(0.02, 0.08, 8192));
    let all: Vec<usize> = (0..input.len()).collect();
    let mut whole = Reconstruction::new(gpu.clone(), &k, rp).unwrap();
    whole.run::<drnet_wgpu::Error>(None, &input, &all, Poses::Track, |_, _| Ok(())).unwrap();
    assert!(whole.frames().iter().skip(1).all(|f| f.tracking.is_some() && f.fused()), "every frame tracked");

    let mut first = Reconstruction::new(gpu.clone(), &k, rp).unwrap();
    first.run::<drnet_wgpu::Error>(None, &input, &all[..3], Poses::Track, |_, _| Ok(())).unwrap();
    let ckpt = d.join("ckpt.safetensors");
    first.save(&ckpt, "the test's run").unwrap();
    let (mut rest, run) = Reconstruction::resume(gpu.clone(), &k, rp, &ckpt).unwrap();
    assert_eq!(run, "the test's run");
    assert_eq!(rest.frames(), first.frames(), "the frames' outcomes as saved");
    rest.run::<drnet_wgpu::Error>(None, &input, &all[3..], Poses::Track, |_, _| Ok(())).unwrap();
    let strip = |r: &Reconstruction| r.frames().iter().map(|f| (f.index, f.timestamp, f.pose, f.tracking, f.fusion.map(|u| (u.touched, u.allocated, u.active, u.voxels_updated, u.blocks)))).collect::<Vec<_>>();
    assert_eq!(strip(&rest), strip(&whole), "frames after the resume");
    assert_eq!(rest.trajectory(), whole.trajectory());
    let (ma, mb) = (whole.mesh(&MeshParams::default()).unwrap(), rest.mesh(&MeshParams::default()).unwrap());
    assert!(ma.positions == mb.positions && ma.triangles == mb.triangles, "mesh");
    // another reconstruction's parameters, or a plain volume file, do not resume
    let other = ReconstructionParams::for_rgbd(params(0.03, 0.12, 8192));
    let e = Reconstruction::resume(gpu.clone(), &k, other, &ckpt).err().unwrap().to_string();
    assert!(e.contains("voxel_size: 0.02, this one voxel_size: 0.03"), "{e}");
    let vol = d.join("vol.safetensors");
    whole.volume().save(&vol, &whole.trajectory()).unwrap();
    let e = Reconstruction::resume(gpu, &k, rp, &vol).err().unwrap().to_string();
    assert!(e.contains("without a reconstruction's state"), "{e}");
}
