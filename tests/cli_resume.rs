//! Long runs that lose nothing, end to end through the binary: `fuse --save` then `fuse --load`
//! on the rest of the sequence gives the mesh and trajectory of fusing it whole; `reconstruct`
//! and `fuse` killed with SIGKILL at seeded moments (before the first checkpoint, right after
//! one, in the middle of writing one) and run again with `--resume` end with the same mesh,
//! trajectory and preview as a run never stopped, byte for byte; checkpoints and volume files
//! of another run, truncated or corrupt are one error line.
//!
//! "The same" is bit-equal: a volume file holds the device's voxels bit for bit, the frames'
//! poses as f64 bits, and every kernel after it computes what it would have computed in the
//! uninterrupted run (the raycast the next frame tracks against is made again from the same
//! volume and pose), so no tolerance is needed; the uninterrupted run is itself deterministic
//! (the first assertion checks two of them agree).
//! `cargo test --release --test cli_resume -- --nocapture` prints the kill moments.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use drnet_synthetic::{default_intrinsics, room_path, room_scene, write_sequence};
use drnet_wgpu::fusion::volume::VolumeFile;
use rand::{rngs::SmallRng, Rng, SeedableRng};

mod common;
use common::cli::{fails, ok, run, temp_dir, BIN};

/// The room along a steady arc, 128x96, exact depth: tracks to within millimetres
/// (tests/cli_reconstruct.rs).
fn sequence(dir: &Path, frames: usize) {
    let k = default_intrinsics(128, 96);
    let poses = room_path(0.1).steady().poses(frames, 30.0, 0.0).unwrap();
    write_sequence(dir, &room_scene(), &k, &poses, 5000.0, 2e-4, |_, _| {}).unwrap();
}

fn same_outputs(a: &Path, b: &Path) {
    for f in ["mesh.ply", "trajectory.txt", "preview.png"] {
        let (x, y) = (std::fs::read(a.join(f)).unwrap(), std::fs::read(b.join(f)).unwrap());
        assert!(x == y, "{f} differs between {} and {}", a.display(), b.display());
    }
}

/// Frames done according to the checkpoint in `out`, if there is one (a file being renamed into
/// place is whole or absent, never half-written).
fn checkpoint_frames(out: &Path) -> Option<usize> {
    let f = VolumeFile::read(&out.join("checkpoint.safetensors")).ok()?;
    match f.extra.tables.get("frames") {
        Some((cols, v)) => Some(v.len() / cols),
        None => f.extra.text.get("frames_done")?.parse().ok(),
    }
}

/// Runs `args` with `--resume` again and again, killing it with SIGKILL: first at a seeded
/// moment in its first second (before any checkpoint: it starts afresh), then `kills` times
/// each at a seeded moment within `window` after a new checkpoint appeared (the write of the
/// next one may be under way); then lets it finish. Returns the frames each kill found saved.
fn run_with_kills(args: &[&dyn AsRef<std::ffi::OsStr>], out: &Path, kills: usize, window: Duration, seed: u64) -> Vec<Option<usize>> {
    // On a fast machine a whole run can end before the kills it was meant to get: each try that
    // ends with fewer than `kills + 1` kills starts again from nothing with every moment (the
    // first kill's and the window) halved; the fifth try's moments are 1/16 of the first's.
    let mut seen = Vec::new();
    for t in 0..5 {
        let _ = std::fs::remove_dir_all(out);
        seen = run_with_kills_once(args, out, kills, window / (1 << t), 1.0 / f64::from(1u32 << t), seed + t);
        if seen.len() > kills {
            break;
        }
        println!("try {t}: the run ended after {} kills; again with moments halved", seen.len());
    }
    seen
}

/// One try of [`run_with_kills`]: the first kill at a seeded moment in `scale` x (50 ms to 1 s).
fn run_with_kills_once(args: &[&dyn AsRef<std::ffi::OsStr>], out: &Path, kills: usize, window: Duration, scale: f64, seed: u64) -> Vec<Option<usize>> {
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut seen = Vec::new();
    for attempt in 0..=kills + 1 {
        let mut c = Command::new(BIN);
        for a in args {
            c.arg(a);
        }
        let mut child = c.arg("--resume").stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap();
        let before = checkpoint_frames(out);
        let kill_at = if attempt == 0 {
            Some(Instant::now() + Duration::from_secs_f64(scale * rng.gen_range(0.05..1.0)))
        } else {
            None
        };
        let mut deadline = kill_at;
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break Some(s);
            }
            if deadline.is_none() && attempt <= kills && checkpoint_frames(out) > before {
                deadline = Some(Instant::now() + Duration::from_secs_f64(rng.gen_range(0.0..window.as_secs_f64())));
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                child.kill().unwrap(); // SIGKILL
                child.wait().unwrap();
                break None;
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        match status {
            Some(s) => {
                let mut err = String::new();
                std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
                assert!(s.success(), "the resumed run failed: {err}");
                println!("killed {} times; the checkpoints held {seen:?} frames at the kills", seen.len());
                return seen;
            }
            None => seen.push(checkpoint_frames(out)),
        }
    }
    panic!("the run did not finish after {kills} kills and a last attempt");
}

#[test]
fn fuse_save_then_load_on_the_rest_is_fusing_it_whole() {
    let d = temp_dir("resume-fuse-load");
    let seq = d.join("seq");
    sequence(&seq, 10);
    let (whole, first, rest) = (d.join("whole"), d.join("first"), d.join("rest"));
    let vol = d.join("first.safetensors");
    ok(&run(&[&"fuse", &seq, &"--voxel", &"0.02", &"--out", &whole]));
    let o = ok(&run(&[&"fuse", &seq, &"--voxel", &"0.02", &"--limit", &"4", &"--out", &first, &"--save", &vol]));
    assert!(o.contains("saved the volume"), "{o}");
    // the volume's own voxel size and truncation are kept without the flags
    let o = ok(&run(&[&"fuse", &seq, &"--start", &"4", &"--load", &vol, &"--out", &rest]));
    assert!(o.contains("loaded"), "{o}");
    same_outputs(&whole, &rest);
    assert_eq!(drnet_wgpu::fusion::trajectory::read_tum(rest.join("trajectory.txt")).unwrap().len(), 10);
    // a flag that would change the stored field, a budget under its blocks, a corrupt file
    fails(&run(&[&"fuse", &seq, &"--load", &vol, &"--voxel", &"0.01", &"--out", &rest]), 2, "--voxel 0.01");
    fails(&run(&[&"fuse", &seq, &"--load", &vol, &"--blocks", &"3", &"--out", &rest]), 2, "--blocks 3");
    let mut bytes = std::fs::read(&vol).unwrap();
    let n = bytes.len();
    bytes[n - 100] ^= 4;
    std::fs::write(d.join("corrupt.safetensors"), &bytes).unwrap();
    fails(&run(&[&"fuse", &seq, &"--load", &d.join("corrupt.safetensors"), &"--out", &rest]), 2, "checksum");
    std::fs::write(d.join("short.safetensors"), &bytes[..n / 2]).unwrap();
    fails(&run(&[&"fuse", &seq, &"--load", &d.join("short.safetensors"), &"--out", &rest]), 2, "truncated");
    fails(&run(&[&"fuse", &seq, &"--load", &seq.join("gt_mesh.ply"), &"--out", &rest]), 2, "not a volume file");
    fails(&run(&[&"fuse", &seq, &"--load", &d.join("none.safetensors"), &"--out", &rest]), 2, "none.safetensors");
}

#[test]
fn killed_reconstruct_resumes_to_the_same_mesh_and_trajectory() {
    let d = temp_dir("resume-reconstruct");
    let seq = d.join("seq");
    sequence(&seq, 14);
    let (a, b, killed) = (d.join("a"), d.join("b"), d.join("killed"));
    let common: [&dyn AsRef<std::ffi::OsStr>; 4] = [&"reconstruct", &seq, &"--rgbd", &"--voxel"];
    ok(&run(&[common[0], common[1], common[2], common[3], &"0.02", &"--out", &a]));
    ok(&run(&[common[0], common[1], common[2], common[3], &"0.02", &"--out", &b]));
    same_outputs(&a, &b);
    let seen = run_with_kills(&[common[0], common[1], common[2], common[3], &"0.02", &"--out", &killed, &"--checkpoint-every", &"2"], &killed, 3, Duration::from_millis(400), 38);
    assert!(seen.len() >= 2 && seen.iter().skip(1).all(|s| s.is_some()), "the kills after a checkpoint found one: {seen:?}");
    same_outputs(&a, &killed);
    // the checkpoint of this run does not resume another
    fails(&run(&[common[0], common[1], common[2], common[3], &"0.04", &"--out", &killed, &"--resume"]), 2, "voxel_size");
    fails(&run(&[common[0], common[1], common[2], common[3], &"0.02", &"--out", &killed, &"--resume", &"--limit", &"5"]), 2, "another run");
    fails(&run(&[common[0], common[1], common[2], common[3], &"0.02", &"--checkpoint-every", &"0"]), 2, "--checkpoint-every");
}

#[test]
fn killed_fuse_resumes_to_the_same_mesh_and_trajectory() {
    let d = temp_dir("resume-fuse");
    let seq = d.join("seq");
    sequence(&seq, 12);
    let (a, killed) = (d.join("a"), d.join("killed"));
    ok(&run(&[&"fuse", &seq, &"--voxel", &"0.02", &"--out", &a]));
    let seen = run_with_kills(&[&"fuse", &seq, &"--voxel", &"0.02", &"--out", &killed, &"--checkpoint-every", &"3"], &killed, 1, Duration::from_millis(100), 39);
    assert!(!seen.is_empty());
    same_outputs(&a, &killed);
    fails(&run(&[&"fuse", &seq, &"--voxel", &"0.02", &"--out", &killed, &"--resume", &"--every", &"2"]), 2, "another run");
}
