//! The pipeline cache file (`gpu::disk_cache`): its format refuses damaged and stale files,
//! concurrent writers leave a whole file, and a device saves its cache, reuses it and rebuilds
//! a damaged or stale one with every kernel still right (the self-check, NaN-poisoned outputs
//! against the CPU's answers).

use std::path::{Path, PathBuf};

use drnet_wgpu::gpu::disk_cache::{decode, encode, fnv1a, CacheFile, Rejected};
use drnet_wgpu::{Gpu, GpuOptions};

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("drnet-pipeline-cache-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Seeded bytes (a stand-in for a driver's data).
fn payload(seed: u64, n: usize) -> Vec<u8> {
    let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect()
}

#[test]
fn the_format_refuses_damaged_and_stale_files() {
    let key = "wgpu_pipeline_cache_vulkan_65541_0 | llvmpipe | driver llvmpipe Mesa 25.0.7 | drnet-wgpu 0.1.0 | shaders 0123";
    let data = payload(1, 5000);
    let file = encode(key, &data);
    assert_eq!(decode(key, &file).unwrap(), &data[..]);
    // an empty payload is a valid file too
    assert_eq!(decode(key, &encode(key, &[])).unwrap(), &[] as &[u8]);
    // another adapter, driver, engine or shader set
    assert_eq!(decode(&key.replace("25.0.7", "22.3.6"), &file), Err(Rejected::Stale));
    // cut short anywhere, or longer than written
    for n in [0, 4, 8, 13, 20, 40, file.len() - 1] {
        assert!(matches!(decode(key, &file[..n]), Err(Rejected::Corrupt(_))), "cut to {n} bytes");
    }
    let mut longer = file.clone();
    longer.push(0);
    assert!(matches!(decode(key, &longer), Err(Rejected::Corrupt(_))));
    // any payload byte changed, or the magic
    for at in [file.len() - data.len(), file.len() - data.len() / 2, file.len() - 1] {
        let mut bad = file.clone();
        bad[at] ^= 0x40;
        assert!(matches!(decode(key, &bad), Err(Rejected::Corrupt(_))), "byte {at} flipped");
    }
    let mut bad = file.clone();
    bad[0] = b'X';
    assert!(matches!(decode(key, &bad), Err(Rejected::Corrupt(_))));
    // a future format is stale, not corrupt
    let mut future = file.clone();
    future[8] = 2;
    assert_eq!(decode(key, &future), Err(Rejected::Stale));
    assert_ne!(fnv1a(b"a"), fnv1a(b"b"));
}

#[test]
fn concurrent_writers_leave_a_whole_file_from_one_of_them() {
    let dir = tmp_dir("concurrent");
    let file = CacheFile { path: dir.join("pipelines-test.bin"), key: "test key".into() };
    let payloads: Vec<Vec<u8>> = (0..4).map(|i| payload(10 + i, 200_000 + 997 * i as usize)).collect();
    let done = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        for p in &payloads {
            let file = &file;
            s.spawn(move || {
                for _ in 0..25 {
                    file.store(p).unwrap();
                }
            });
        }
        let reader = s.spawn(|| {
            let mut seen = 0;
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                if let Ok(bytes) = std::fs::read(&file.path) {
                    let got = decode(&file.key, &bytes).expect("a reader saw a partial or mixed file");
                    assert!(payloads.iter().any(|p| p == got), "a file that no writer wrote");
                    seen += 1;
                }
            }
            seen
        });
        // the writers finish first (scoped threads are joined in order below)
        while std::fs::read(&file.path).is_err() {
            std::thread::yield_now();
        }
        std::thread::sleep(std::time::Duration::from_millis(300));
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        assert!(reader.join().unwrap() > 0);
    });
    let got = file.load().expect("the last writer's file");
    assert!(payloads.contains(&got));
    // no temporary file is left behind
    let left: Vec<String> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(left, vec!["pipelines-test.bin".to_string()]);
    let _ = std::fs::remove_dir_all(&dir);
}

fn device(dir: &Path) -> Gpu {
    let gpu = Gpu::new(&GpuOptions { adapter: drnet_wgpu::AdapterChoice::from_env(), pipeline_cache_dir: Some(dir.to_path_buf()), ..Default::default() }).unwrap();
    // every kernel, on poisoned outputs, against the CPU's answers
    gpu.self_check().unwrap();
    gpu
}

/// Whether wgpu keeps a pipeline cache on this adapter (Vulkan with PIPELINE_CACHE).
fn has_cache(gpu: &Gpu) -> bool {
    gpu.pipeline_cache_file().is_some()
}

#[test]
fn a_device_saves_its_cache_and_rebuilds_a_damaged_or_stale_one() {
    let dir = tmp_dir("device");
    let gpu = device(&dir);
    if !has_cache(&gpu) {
        // nothing to keep on this backend: no file may appear either
        drop(gpu);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "a file was written for an adapter without a pipeline cache");
        return;
    }
    let path = gpu.pipeline_cache_file().unwrap().to_path_buf();
    assert!(path.starts_with(&dir));
    let key = CacheFile::new(&dir, &gpu.info).unwrap().key;
    assert!(gpu.save_pipeline_cache().unwrap(), "the first save writes the file");
    assert!(!gpu.save_pipeline_cache().unwrap(), "nothing new: not written again");
    drop(gpu);
    let first = std::fs::read(&path).unwrap();
    let data = decode(&key, &first).unwrap().to_vec();
    assert!(!data.is_empty());

    // reused: the next device starts from it; the file stays whole
    let gpu = device(&dir);
    drop(gpu);
    assert!(!decode(&key, &std::fs::read(&path).unwrap()).unwrap().is_empty());

    // damaged in its payload, cut short, garbage, or stale: refused, the kernels still right,
    // and the file rebuilt whole for this driver
    let mut flipped = first.clone();
    let n = flipped.len();
    flipped[n - data.len() / 2] ^= 0xff;
    let stale = encode(&key.replace("drnet-wgpu", "drnet-wgpu-old"), &data);
    for (what, bytes) in [("flipped", flipped), ("cut", first[..first.len() / 2].to_vec()), ("garbage", payload(99, 4096)), ("stale", stale)] {
        std::fs::write(&path, &bytes).unwrap();
        let gpu = device(&dir);
        drop(gpu);
        let now = std::fs::read(&path).unwrap();
        assert!(decode(&key, &now).is_ok(), "{what}: the file was not rebuilt");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn devices_in_parallel_share_one_file() {
    let dir = tmp_dir("parallel");
    let key = std::thread::scope(|s| {
        let hs: Vec<_> = (0..3)
            .map(|_| {
                s.spawn(|| {
                    let gpu = device(&dir);
                    let key = CacheFile::new(&dir, &gpu.info).map(|f| f.key);
                    drop(gpu);
                    key
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).next().unwrap()
    });
    let files: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    match key {
        Some(key) => {
            assert_eq!(files.len(), 1, "one file, no temporary left: {files:?}");
            assert!(decode(&key, &std::fs::read(&files[0]).unwrap()).is_ok());
        }
        None => assert!(files.is_empty(), "a file was written for an adapter without a pipeline cache"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}
