//! Volume files: a volume's blocks, its parameters and the trajectory fused into it, in one
//! [safetensors](https://github.com/huggingface/safetensors) file that any safetensors reader
//! opens (`safetensors.numpy.load_file` in Python), written atomically (to a temporary name,
//! renamed when whole: [`crate::io::write_atomic`]) and checked when read.
//!
//! **Format version 1.** The header's metadata (strings):
//!
//! | key | value |
//! |---|---|
//! | `format` | `drnet-wgpu volume` |
//! | `version` | `1` |
//! | `voxel_size`, `truncation`, `depth_min`, `depth_max`, `weight_cap` | the [`TsdfParams`], f32 in decimal (shortest form that reads back to the same bits) |
//! | `block_budget` | the budget the volume was made with |
//! | `checksum` | `crc32:` and 8 hex digits: CRC-32 (IEEE) of everything else (below) |
//! | `extra.NAME` | an application's strings (a checkpoint's run), optional |
//!
//! The tensors (little-endian; `n` blocks, `m` poses):
//!
//! | name | dtype | shape | holds |
//! |---|---|---|---|
//! | `keys` | I32 | `[n, 3]` | block coordinates (block `k` holds voxels `8k .. 8k + 7`), sorted ascending, distinct, each in `[-512, 512)` |
//! | `tsdf` | F32 | `[n, 8, 8, 8]` | by block, then voxel `[z, y, x]`: the truncated signed distance / truncation, in [-1, 1] |
//! | `weight` | F32 | `[n, 8, 8, 8]` | the running weight, 0 (never observed) to `weight_cap` |
//! | `color` | U8 | `[n, 8, 8, 8, 4]` | RGBA8 (alpha 255 once a colour was fused) |
//! | `trajectory` | F64 | `[m, 13]` | the poses fused, in order: timestamp (s), then camera-to-world `[R t]` row-major (3 x 4) |
//! | `extra.NAME` | F64 | `[rows, cols]` | an application's tables (a checkpoint's frames), optional |
//!
//! A voxel never observed holds weight, tsdf and colour 0, as the device's atlas does; a file
//! holds the device's voxels bit for bit, so a volume saved and loaded integrates the next
//! frames exactly as the volume it was saved from.
//!
//! The checksum runs over the metadata without `checksum` (each key, a 0 byte, its value, a 0
//! byte, keys in byte order), then each tensor in name order: its name, a 0 byte, its dtype, a 0
//! byte, each dimension as a little-endian u64, a 0xff byte, its data. So a flipped bit anywhere
//! but in the header's layout (which the safetensors reader checks) is found.
//!
//! Reading checks, before anything reaches a device: the safetensors layout (lengths,
//! offsets, a truncated file), the format and version, the checksum, the parameters, every
//! tensor's dtype and shape, the keys' order and range, every voxel finite with a weight in
//! `[0, weight_cap]`, every pose a finite rigid transform. A file failing one is an error naming
//! it and what is wrong ([`Error::Dataset`]).

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use crate::error::{Error, Result};
use crate::fusion::camera::Pose;
use crate::fusion::trajectory::StampedPose;
use crate::fusion::tsdf::{TsdfParams, BLOCK, BLOCK_VOXELS};
use crate::gpu::Gpu;
use crate::io::write_atomic;

use super::readback::BlockData;
use super::table::KEY_BIAS;
use super::Volume;

// the tensors' bytes are the host's: the format is little-endian
const _: () = assert!(cfg!(target_endian = "little"), "volume files are written from the host's bytes: a little-endian host");

/// The `format` of a volume file's metadata.
pub const FORMAT: &str = "drnet-wgpu volume";
/// The format version this build writes and reads.
pub const VERSION: u32 = 1;
/// Columns of the `trajectory` tensor: timestamp, then `[R t]` row-major.
pub const POSE_COLS: usize = 13;
/// Prefix of an application's metadata keys and tensors.
pub const EXTRA_PREFIX: &str = "extra.";

/// An application's state stored beside the volume (a checkpoint's run and frames).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VolumeExtra {
    /// Strings, stored as metadata `extra.NAME`.
    pub text: BTreeMap<String, String>,
    /// f64 tables (columns, values row by row), stored as F64 tensors `extra.NAME` `[rows, columns]`.
    pub tables: BTreeMap<String, (usize, Vec<f64>)>,
}

/// What a volume file holds (see the module documentation for the format).
#[derive(Clone, Debug, PartialEq)]
pub struct VolumeFile {
    pub params: TsdfParams,
    pub blocks: BlockData,
    /// The poses fused into the volume, in order.
    pub trajectory: Vec<StampedPose>,
    pub extra: VolumeExtra,
}

/// One tensor to write: name, dtype, shape, bytes.
struct Out<'a> {
    name: String,
    dtype: Dtype,
    shape: Vec<usize>,
    data: &'a [u8],
}

fn dtype_name(d: Dtype) -> &'static str {
    match d {
        Dtype::F64 => "F64",
        Dtype::F32 => "F32",
        Dtype::I32 => "I32",
        Dtype::U8 => "U8",
        _ => "other",
    }
}

/// The checksum of the metadata (without `checksum`) and the tensors, both in name order.
fn checksum<'a>(meta: &BTreeMap<String, String>, tensors: impl Iterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>) -> String {
    let mut h = crc32fast::Hasher::new();
    for (k, v) in meta.iter().filter(|(k, _)| k.as_str() != "checksum") {
        h.update(k.as_bytes());
        h.update(&[0]);
        h.update(v.as_bytes());
        h.update(&[0]);
    }
    for (name, dtype, shape, data) in tensors {
        h.update(name.as_bytes());
        h.update(&[0]);
        h.update(dtype_name(dtype).as_bytes());
        h.update(&[0]);
        for &d in shape {
            h.update(&(d as u64).to_le_bytes());
        }
        h.update(&[0xff]);
        h.update(data);
    }
    format!("crc32:{:08x}", h.finalize())
}

fn params_meta(p: &TsdfParams) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("format".to_string(), FORMAT.to_string());
    m.insert("version".to_string(), VERSION.to_string());
    for (k, v) in [("voxel_size", p.voxel_size), ("truncation", p.truncation), ("depth_min", p.depth_min), ("depth_max", p.depth_max), ("weight_cap", p.weight_cap)] {
        m.insert(k.to_string(), v.to_string());
    }
    m.insert("block_budget".to_string(), p.block_budget.to_string());
    m
}

impl VolumeFile {
    /// Writes the file at `path` atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        self.params.validate()?;
        self.blocks.check()?;
        let n = self.blocks.len();
        let poses: Vec<f64> = self
            .trajectory
            .iter()
            .flat_map(|s| {
                let m = s.pose.matrix();
                let mut row = [s.timestamp; POSE_COLS];
                row[1..].copy_from_slice(&[m[0], m[1], m[2]].concat());
                row
            })
            .collect();
        let mut meta = params_meta(&self.params);
        for (k, v) in &self.extra.text {
            meta.insert(format!("{EXTRA_PREFIX}{k}"), v.clone());
        }
        let cube = |last: Option<usize>| {
            let mut s = vec![n, BLOCK as usize, BLOCK as usize, BLOCK as usize];
            s.extend(last);
            s
        };
        let mut tensors = vec![
            Out { name: "trajectory".into(), dtype: Dtype::F64, shape: vec![self.trajectory.len(), POSE_COLS], data: bytemuck::cast_slice(&poses) },
            Out { name: "keys".into(), dtype: Dtype::I32, shape: vec![n, 3], data: bytemuck::cast_slice(&self.blocks.keys) },
            Out { name: "tsdf".into(), dtype: Dtype::F32, shape: cube(None), data: bytemuck::cast_slice(&self.blocks.tsdf) },
            Out { name: "weight".into(), dtype: Dtype::F32, shape: cube(None), data: bytemuck::cast_slice(&self.blocks.weight) },
            Out { name: "color".into(), dtype: Dtype::U8, shape: cube(Some(4)), data: bytemuck::cast_slice(&self.blocks.color) },
        ];
        for (k, (cols, v)) in &self.extra.tables {
            if *cols == 0 || v.len() % cols != 0 {
                return Err(Error::shape("volume file table", format!("'{k}': {} values in rows of {cols}", v.len())));
            }
            tensors.insert(1, Out { name: format!("{EXTRA_PREFIX}{k}"), dtype: Dtype::F64, shape: vec![v.len() / cols, *cols], data: bytemuck::cast_slice(v) });
        }
        let mut by_name: Vec<&Out> = tensors.iter().collect();
        by_name.sort_by(|a, b| a.name.cmp(&b.name));
        let sum = checksum(&meta, by_name.iter().map(|t| (t.name.as_str(), t.dtype, &t.shape[..], t.data)));
        meta.insert("checksum".to_string(), sum);
        // the header: the metadata and each tensor's place, in the order written (8-byte
        // dtypes first, so every tensor is aligned to its element), padded to 8 bytes
        let mut header = serde_json::Map::new();
        header.insert("__metadata__".into(), serde_json::to_value(&meta).expect("strings"));
        let mut offset = 0usize;
        for t in &tensors {
            let end = offset + t.data.len();
            header.insert(t.name.clone(), serde_json::json!({"dtype": dtype_name(t.dtype), "shape": t.shape, "data_offsets": [offset, end]}));
            offset = end;
        }
        let mut header = serde_json::to_vec(&serde_json::Value::Object(header)).expect("a JSON object");
        header.resize(header.len().next_multiple_of(8), b' ');
        write_atomic(path, |w| {
            w.write_all(&(header.len() as u64).to_le_bytes())?;
            w.write_all(&header)?;
            for t in &tensors {
                w.write_all(t.data)?;
            }
            Ok(())
        })
    }

    /// Reads the volume file at `path` (see [`VolumeFile::parse`]).
    pub fn read(path: &Path) -> Result<VolumeFile> {
        let bytes = std::fs::read(path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
        VolumeFile::parse(&bytes, path)
    }

    /// Parses a volume file's bytes (`path` names it in errors), with every check of the
    /// module documentation.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<VolumeFile> {
        let bad = |m: String| Error::Dataset { path: path.to_path_buf(), message: m };
        let st = SafeTensors::deserialize(bytes).map_err(|e| bad(format!("not a volume file (a safetensors file), or a truncated one: safetensors finds {e:?}")))?;
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| bad(format!("not a volume file ({e:?})")))?;
        let meta: BTreeMap<String, String> = header.metadata().clone().unwrap_or_else(HashMap::new).into_iter().collect();
        let get = |k: &str| meta.get(k).ok_or_else(|| bad(format!("a volume file needs '{k}' in its metadata; this one has none")));
        if meta.get("format").map(String::as_str) != Some(FORMAT) {
            return Err(bad(format!("not a drnet-wgpu volume file (its metadata's format is {:?}, not '{FORMAT}')", meta.get("format"))));
        }
        match get("version")?.parse::<u32>() {
            Ok(VERSION) => {}
            Ok(v) if v > VERSION => return Err(bad(format!("volume file format version {v}, newer than this build reads ({VERSION}): use a newer drnet-wgpu"))),
            _ => return Err(bad(format!("volume file format version '{}': this build reads version {VERSION}", get("version")?))),
        }
        let mut views: Vec<(String, safetensors::tensor::TensorView)> = st.tensors();
        views.sort_by(|a, b| a.0.cmp(&b.0));
        let want = get("checksum")?;
        let got = checksum(&meta, views.iter().map(|(n, v)| (n.as_str(), v.dtype(), v.shape(), v.data())));
        if *want != got {
            return Err(bad(format!("the file is corrupt: its checksum is {want} but its contents give {got}")));
        }
        let num = |k: &str| -> Result<f32> { get(k)?.parse::<f32>().map_err(|_| bad(format!("'{k}' = '{}' is not a number", meta[k]))) };
        let params = TsdfParams {
            voxel_size: num("voxel_size")?,
            truncation: num("truncation")?,
            depth_min: num("depth_min")?,
            depth_max: num("depth_max")?,
            weight_cap: num("weight_cap")?,
            block_budget: get("block_budget")?.parse().map_err(|_| bad(format!("'block_budget' = '{}' is not a block count", meta["block_budget"])))?,
        };
        params.validate().map_err(|e| bad(e.to_string()))?;

        let mut tensors: BTreeMap<String, safetensors::tensor::TensorView> = views.into_iter().collect();
        let mut take = |name: &str, dtype: Dtype, shape: &dyn Fn(&[usize]) -> bool, expect: &str| -> Result<Vec<u8>> {
            let t = tensors.remove(name).ok_or_else(|| bad(format!("a volume file needs the tensor '{name}'; this one has none")))?;
            if t.dtype() != dtype || !shape(t.shape()) {
                return Err(bad(format!("tensor '{name}' is {:?} {:?}; a volume file's is {} {expect}", t.dtype(), t.shape(), dtype_name(dtype))));
            }
            Ok(t.data().to_vec())
        };
        let keys = take("keys", Dtype::I32, &|s| s.len() == 2 && s[1] == 3, "[n, 3]")?;
        let n = keys.len() / 12;
        let e = BLOCK as usize;
        let cube = move |s: &[usize]| s.len() == 4 && s == [n, e, e, e];
        let tsdf = take("tsdf", Dtype::F32, &cube, "[n, 8, 8, 8] (n blocks)")?;
        let weight = take("weight", Dtype::F32, &cube, "[n, 8, 8, 8] (n blocks)")?;
        let color = take("color", Dtype::U8, &move |s| s == [n, e, e, e, 4], "[n, 8, 8, 8, 4] (n blocks)")?;
        let poses = take("trajectory", Dtype::F64, &|s| s.len() == 2 && s[1] == POSE_COLS, "[m, 13]")?;
        let mut extra = VolumeExtra::default();
        for (k, v) in &meta {
            if let Some(name) = k.strip_prefix(EXTRA_PREFIX) {
                extra.text.insert(name.to_string(), v.clone());
            }
        }
        for (name, t) in std::mem::take(&mut tensors) {
            let Some(short) = name.strip_prefix(EXTRA_PREFIX) else {
                return Err(bad(format!("unexpected tensor '{name}' in a volume file of version {VERSION}")));
            };
            if t.dtype() != Dtype::F64 || t.shape().len() != 2 || t.shape()[1] == 0 {
                return Err(bad(format!("tensor '{name}' is {:?} {:?}; an extra table is F64 [rows, columns]", t.dtype(), t.shape())));
            }
            extra.tables.insert(short.to_string(), (t.shape()[1], bytemuck::pod_collect_to_vec(t.data())));
        }

        let keys: Vec<[i32; 3]> = bytemuck::pod_collect_to_vec(&keys);
        if n > params.block_budget as usize {
            return Err(bad(format!("{n} blocks, over the file's own block budget of {}", params.block_budget)));
        }
        let b = KEY_BIAS as i32;
        if let Some(k) = keys.iter().find(|k| k.iter().any(|&c| !(-b..b).contains(&c))) {
            return Err(bad(format!("block {k:?} is outside the volume's range of [-{b}, {b}) an axis")));
        }
        if let Some(w) = keys.windows(2).find(|w| w[0] >= w[1]) {
            return Err(bad(format!("the block keys are not sorted and distinct ({:?} before {:?})", w[0], w[1])));
        }
        let tsdf: Vec<f32> = bytemuck::pod_collect_to_vec(&tsdf);
        let weight: Vec<f32> = bytemuck::pod_collect_to_vec(&weight);
        if let Some(i) = tsdf.iter().position(|t| !t.is_finite()) {
            return Err(bad(format!("voxel {} of block {:?} has a tsdf of {}", i % BLOCK_VOXELS, keys[i / BLOCK_VOXELS], tsdf[i])));
        }
        if let Some(i) = weight.iter().position(|w| !(*w >= 0.0 && *w <= params.weight_cap)) {
            return Err(bad(format!("voxel {} of block {:?} has a weight of {}, outside [0, {}]", i % BLOCK_VOXELS, keys[i / BLOCK_VOXELS], weight[i], params.weight_cap)));
        }
        let color: Vec<u32> = bytemuck::pod_collect_to_vec(&color);
        let poses: Vec<f64> = bytemuck::pod_collect_to_vec(&poses);
        let mut trajectory = Vec::with_capacity(poses.len() / POSE_COLS);
        for (i, row) in poses.chunks_exact(POSE_COLS).enumerate() {
            let r = |o: usize| [row[o], row[o + 1], row[o + 2]];
            let pose = Pose { r: [r(1), r(5), r(9)], t: [row[4], row[8], row[12]] };
            if !row[0].is_finite() || pose.validate().is_err() {
                return Err(bad(format!("pose {i} of the trajectory (timestamp {}) is not a finite rigid transform", row[0])));
            }
            trajectory.push(StampedPose { timestamp: row[0], pose });
        }
        Ok(VolumeFile { params, blocks: BlockData { keys, tsdf, weight, color }, trajectory, extra })
    }

    /// The file's volume on `gpu`, with the file's block budget or `budget` (which must hold
    /// the file's blocks).
    pub fn volume(&self, gpu: std::sync::Arc<Gpu>, budget: Option<u32>) -> Result<Volume> {
        let params = TsdfParams { block_budget: budget.unwrap_or(self.params.block_budget), ..self.params };
        Volume::from_blocks(gpu, params, &self.blocks)
    }
}
