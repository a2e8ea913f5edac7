//! Reading a weight file: safetensors with the config in its metadata.
//!
//! Every tensor the configuration needs must be present with the right shape and a
//! supported dtype (f32, f16, bf16), finite, and nothing unexpected may be left over; each
//! failure names the tensor. A truncated file or a header that lies about sizes is caught by
//! the safetensors parser and reported, never read past.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use crate::error::{Error, Result};
use crate::model::config::Config;

pub const FORMAT: &str = "drnet-wgpu";
pub const FORMAT_VERSION: &str = "1";

struct Entry {
    shape: Vec<usize>,
    data: Vec<f32>,
}

enum Source {
    File(BTreeMap<String, Entry>),
    /// Seeded values of the right shapes (benchmarks: the architecture's speed without a file).
    Random(RefCell<u64>),
}

/// The tensors of a weight file, handed out by name to [`crate::model::Network::load`], which
/// states the shape it expects; [`WeightFile::finish`] then reports any tensor nobody asked for.
pub struct WeightFile {
    pub config: Config,
    /// Free-form metadata of the file (besides format and config).
    pub metadata: BTreeMap<String, String>,
    source: Source,
    used: RefCell<BTreeSet<String>>,
    /// Bytes of the tensors as stored.
    pub stored_bytes: u64,
}

fn err(m: impl Into<String>) -> Error {
    Error::Weights(m.into())
}

/// Puts the weight file's path before a weights error (once): for the errors of reading
/// `path`, then of loading its network.
pub fn in_file(path: &Path) -> impl Fn(Error) -> Error + '_ {
    move |e| match e {
        Error::Weights(_) => e.context(path.display()),
        e => e,
    }
}

impl WeightFile {
    pub fn open(path: &Path) -> Result<WeightFile> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        Self::from_bytes(&bytes).map_err(in_file(path))
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<WeightFile> {
        let (_, meta) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| err(format!("not a readable safetensors file ({e})")))?;
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| err(format!("not a readable safetensors file ({e})")))?;
        let mut metadata: BTreeMap<String, String> = meta.metadata().clone().unwrap_or_default().into_iter().collect();
        match metadata.remove("format").as_deref() {
            Some(FORMAT) => {}
            Some(f) => return Err(err(format!("metadata format is '{f}', expected '{FORMAT}'"))),
            None => return Err(err(format!("no 'format' metadata: not a {FORMAT} weight file (export it with weights-tools/export.py)"))),
        }
        match metadata.remove("format_version").as_deref() {
            Some(FORMAT_VERSION) => {}
            v => return Err(err(format!("unsupported format_version {v:?}; this engine reads version {FORMAT_VERSION}"))),
        }
        let config = Config::from_json(&metadata.remove("config").ok_or_else(|| err("no 'config' metadata"))?)?;
        let mut tensors = BTreeMap::new();
        let mut stored_bytes = 0;
        for (name, view) in st.tensors() {
            let raw = view.data();
            stored_bytes += raw.len() as u64;
            let data: Vec<f32> = match view.dtype() {
                safetensors::Dtype::F32 => raw.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
                safetensors::Dtype::F16 => raw.chunks_exact(2).map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32()).collect(),
                safetensors::Dtype::BF16 => raw.chunks_exact(2).map(|b| half::bf16::from_le_bytes([b[0], b[1]]).to_f32()).collect(),
                d => return Err(err(format!("tensor '{name}' has dtype {d:?}; supported: F32, F16, BF16"))),
            };
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(err(format!("tensor '{name}' holds a non-finite value ({}) at element {i}", data[i])));
            }
            tensors.insert(name, Entry { shape: view.shape().to_vec(), data });
        }
        Ok(WeightFile { config, metadata, source: Source::File(tensors), used: Default::default(), stored_bytes })
    }

    /// Seeded weights of the right shapes for `config` (batch-norm near identity so that
    /// activations stay in range): for measuring speed without a trained file.
    pub fn random(config: Config, seed: u64) -> Result<WeightFile> {
        config.validate()?;
        Ok(WeightFile {
            config,
            metadata: BTreeMap::new(),
            source: Source::Random(RefCell::new(seed.max(1))),
            used: Default::default(),
            stored_bytes: 0,
        })
    }

    /// The tensor `name`, which must have `shape`.
    pub fn tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        self.used.borrow_mut().insert(name.to_string());
        match &self.source {
            Source::File(t) => {
                let e = t.get(name).ok_or_else(|| err(format!("missing tensor '{name}' (expected shape {shape:?})")))?;
                if e.shape != shape {
                    return Err(err(format!("tensor '{name}' has shape {:?}, expected {shape:?}", e.shape)));
                }
                Ok(e.data.clone())
            }
            Source::Random(state) => {
                let n: usize = shape.iter().product();
                let mut s = state.borrow_mut();
                let fan_in: usize = shape.iter().skip(1).product::<usize>().max(1);
                let last = name.rsplit('.').next().unwrap_or("");
                let scale = (2.0 / fan_in as f32).sqrt();
                Ok((0..n)
                    .map(|_| {
                        *s ^= *s << 13;
                        *s ^= *s >> 7;
                        *s ^= *s << 17;
                        let u = (*s >> 40) as f32 / (1u64 << 24) as f32; // [0, 1)
                        match last {
                            "running_var" => 1.0 + 0.1 * u,
                            "running_mean" | "bias" => 0.1 * (u - 0.5),
                            "weight" if shape.len() == 1 => 1.0 + 0.1 * (u - 0.5),
                            _ => scale * (2.0 * u - 1.0),
                        }
                    })
                    .collect())
            }
        }
    }

    /// Fails if the file holds tensors the configuration does not use.
    pub fn finish(&self) -> Result<()> {
        if let Source::File(t) = &self.source {
            let used = self.used.borrow();
            let extra: Vec<&String> = t.keys().filter(|k| !used.contains(*k)).collect();
            if !extra.is_empty() {
                let shown: Vec<&str> = extra.iter().take(5).map(|s| s.as_str()).collect();
                return Err(err(format!(
                    "{} unexpected tensor(s) for this config, e.g. '{}': the file does not match its config",
                    extra.len(),
                    shown.join("', '")
                )));
            }
        }
        Ok(())
    }

    /// Parameters in the file.
    pub fn parameter_count(&self) -> usize {
        match &self.source {
            Source::File(t) => t.values().map(|e| e.data.len()).sum(),
            Source::Random(_) => 0,
        }
    }
}
