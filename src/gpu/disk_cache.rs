//! The driver's compiled pipelines kept across processes: wgpu's pipeline cache (Vulkan's
//! `VkPipelineCache`) saved in a file of the user's cache folder and handed back to the driver
//! by the next process on the same adapter, driver and shaders.
//!
//! The file is `$DRNET_CACHE_DIR` (else `$XDG_CACHE_HOME/drnet-wgpu`, else
//! `~/.cache/drnet-wgpu`) `/pipelines-<backend>-<vendor>-<device>-<driver hash>.bin`: one file
//! per adapter and driver. It holds a header (magic, format version, the key: the adapter,
//! the driver and its version, the engine's version and a hash of every shader it was built
//! with, `DRNET_SHADERS_HASH` from `build.rs`), the payload's length and a 64-bit FNV-1a hash of
//! the payload, then the payload (wgpu's data, with wgpu's own header, which the driver's
//! header follows). A file whose header, key, length or hash does not match is not handed to
//! the driver: it is logged and replaced when this process saves. A file is written whole to a
//! temporary name in the same folder and renamed over the old one, so concurrent processes
//! each see a whole file, from one process or another; the last to save wins (the cache is an
//! optimisation: a process that loses its additions compiles them again next time).
//! `DRNET_PIPELINE_CACHE=off` turns the file off.
//!
//! What it saves is the driver's business: on lavapipe the pipeline creation before the
//! compile (measured in `docs/performance.md`: the machine code is compiled at a kernel's
//! first dispatch and kept by Mesa's own shader cache, not in the pipeline cache).

use std::path::{Path, PathBuf};

/// Environment variable naming the cache folder.
pub const CACHE_DIR_ENV: &str = "DRNET_CACHE_DIR";
/// Environment variable turning the pipeline cache file off (`off`).
pub const PIPELINE_CACHE_ENV: &str = "DRNET_PIPELINE_CACHE";

const MAGIC: &[u8; 8] = b"DRNETPC\0";
const FORMAT: u32 = 1;
/// A payload larger than this is not saved (the driver's cache only grows within a process).
pub const MAX_PAYLOAD: usize = 256 << 20;

/// 64-bit FNV-1a.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Why a file's contents were not used.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Rejected {
    /// Not a pipeline cache file of this format, cut short, or its payload does not match its hash.
    Corrupt(&'static str),
    /// Written for another adapter, driver, engine or shaders.
    Stale,
}

/// The file's bytes for `key` and `payload`.
pub fn encode(key: &str, payload: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(40 + key.len() + payload.len());
    v.extend_from_slice(MAGIC);
    v.extend_from_slice(&FORMAT.to_le_bytes());
    v.extend_from_slice(&(key.len() as u32).to_le_bytes());
    v.extend_from_slice(key.as_bytes());
    v.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    v.extend_from_slice(&fnv1a(payload).to_le_bytes());
    v.extend_from_slice(payload);
    v
}

/// The payload of a file's `bytes` written for `key`, checked.
pub fn decode<'a>(key: &str, bytes: &'a [u8]) -> Result<&'a [u8], Rejected> {
    let take = |at: &mut usize, n: usize| -> Result<&'a [u8], Rejected> {
        let s = bytes.get(*at..*at + n).ok_or(Rejected::Corrupt("cut short"))?;
        *at += n;
        Ok(s)
    };
    let mut at = 0;
    if take(&mut at, 8)? != MAGIC {
        return Err(Rejected::Corrupt("not a pipeline cache file"));
    }
    let u32_at = |at: &mut usize| -> Result<u32, Rejected> { Ok(u32::from_le_bytes(take(at, 4)?.try_into().unwrap())) };
    let u64_at = |at: &mut usize| -> Result<u64, Rejected> { Ok(u64::from_le_bytes(take(at, 8)?.try_into().unwrap())) };
    if u32_at(&mut at)? != FORMAT {
        return Err(Rejected::Stale);
    }
    let key_len = u32_at(&mut at)? as usize;
    let file_key = take(&mut at, key_len)?;
    let len = u64_at(&mut at)?;
    let hash = u64_at(&mut at)?;
    // the key first: a file of another driver is stale even if it is also damaged
    if file_key != key.as_bytes() {
        return Err(Rejected::Stale);
    }
    let payload = &bytes[at..];
    if payload.len() as u64 != len {
        return Err(Rejected::Corrupt("its length does not match its header"));
    }
    if fnv1a(payload) != hash {
        return Err(Rejected::Corrupt("its contents do not match their hash"));
    }
    Ok(payload)
}

/// The cache folder: `DRNET_CACHE_DIR`, `XDG_CACHE_HOME/drnet-wgpu`, `~/.cache/drnet-wgpu`
/// (on Windows `LOCALAPPDATA\drnet-wgpu`); `None` when none is known.
pub fn default_dir() -> Option<PathBuf> {
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    if let Some(d) = var(CACHE_DIR_ENV) {
        return Some(d);
    }
    if let Some(d) = var("XDG_CACHE_HOME") {
        return Some(d.join("drnet-wgpu"));
    }
    if cfg!(windows) {
        return var("LOCALAPPDATA").map(|d| d.join("drnet-wgpu"));
    }
    var("HOME").map(|h| h.join(".cache").join("drnet-wgpu"))
}

/// Whether `DRNET_PIPELINE_CACHE` turns the file off.
pub fn disabled_by_env() -> bool {
    std::env::var(PIPELINE_CACHE_ENV).is_ok_and(|v| matches!(v.trim().to_ascii_lowercase().as_str(), "off" | "0" | "false" | "no"))
}

/// One adapter's pipeline cache file.
#[derive(Clone, Debug)]
pub struct CacheFile {
    pub path: PathBuf,
    /// What the file must have been written for.
    pub key: String,
}

impl CacheFile {
    /// The file for `info` in `dir`; `None` where wgpu keeps no pipeline cache for the backend.
    pub fn new(dir: &Path, info: &wgpu::AdapterInfo) -> Option<CacheFile> {
        let adapter = wgpu::util::pipeline_cache_key(info)?;
        let driver = format!("{} {}", info.driver, info.driver_info);
        let key = format!(
            "{adapter} | {} | driver {driver} | drnet-wgpu {} | shaders {}",
            info.name,
            env!("CARGO_PKG_VERSION"),
            env!("DRNET_SHADERS_HASH")
        );
        let name = format!(
            "pipelines-{}-{:x}-{:x}-{:016x}.bin",
            format!("{:?}", info.backend).to_ascii_lowercase(),
            info.vendor,
            info.device,
            fnv1a(format!("{} {driver}", info.name).as_bytes())
        );
        Some(CacheFile { path: dir.join(name), key })
    }

    /// The checked payload, or `None` (no file; or one that is rejected, which is logged).
    pub fn load(&self) -> Option<Vec<u8>> {
        let bytes = match std::fs::read(&self.path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
            Err(e) => {
                log::warn!("pipeline cache {}: cannot read it ({e}); pipelines are compiled afresh", self.path.display());
                return None;
            }
        };
        match decode(&self.key, &bytes) {
            Ok(p) => Some(p.to_vec()),
            Err(why) => {
                log::info!("pipeline cache {}: not used ({why:?}); it is rebuilt", self.path.display());
                None
            }
        }
    }

    /// Writes `payload` as the file, atomically (a temporary file in the same folder, renamed
    /// over it); makes the folder when missing.
    pub fn store(&self, payload: &[u8]) -> std::io::Result<()> {
        use std::io::Write as _;
        let dir = self.path.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir)?;
        static SEQ: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let seq = SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
        let file_name = self.path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let tmp = dir.join(format!(".{file_name}.{}-{seq}-{nanos}.tmp", std::process::id()));
        let result = (|| {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&encode(&self.key, payload))?;
            f.sync_all()?;
            drop(f);
            std::fs::rename(&tmp, &self.path)
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        result
    }
}
