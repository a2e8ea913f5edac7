//! A frame of the volume, one submission (`shaders/fusion_integrate.wgsl`), then its counters
//! are read back: `touch` per 8 x 8 tile of pixels (the frame's inputs into r32 frame textures;
//! every block of the tile's bands looked up once: found blocks are stamped, missing ones enter
//! the frame's candidate set once), `allocate` per candidate (a block index under the budget by
//! `atomicAdd`, the key inserted by `atomicCompareExchangeWeak`; over budget: refused, counted),
//! then `integrate` per voxel of the active blocks, dispatched indirectly from the counts the
//! device wrote. Only allocated blocks ever enter the table (candidates are distinct and not in
//! it), so it never holds more than the budget's keys. The counts are the oracle's
//! ([`crate::fusion::reference::integrate`]); `docs/fusion.md` part 2 has the design and figures.

use std::mem::{offset_of, size_of};

use crate::error::{Error, Result};
use crate::fusion::camera::{Camera32, Intrinsics, Pose};
use crate::fusion::frame::DepthFrame;
use crate::fusion::tsdf::AllocationReport;
use crate::gpu::buffers::{read_buffer, readback_buffer, storage_buffer, ParamsBuffer};
use crate::gpu::kernel::{groups, Dispatch, IndirectDispatch};
use crate::gpu::shader::{Atomic, Interface, Shader};
use crate::gpu::tensor::map_read;
use crate::gpu::Gpu;
use crate::gpu::shader::wgsl_struct;

use super::atlas::pack_rgb;
use super::storage::Storage;
use super::table::{pack_key, BlockTable, KEY_BIAS, TABLE};

mod consts {
    crate::gpu::shader::wgsl_consts! { FLAGS:
        /// The frame has a colour image.
        F_COLOR: u32 = 1,
        /// The frame has a confidence map.
        F_CONFIDENCE: u32 = 2,
    }
}
use consts::*;

/// A `touch` invocation's tile of pixels is TOUCH_TILE a side (`TILE` in the shader).
const TOUCH_TILE: u32 = 8;
/// The frame's candidate set has at least this many slots, at most `MAX_FRAME_SLOTS`.
const MIN_FRAME_SLOTS: u32 = 4096;
const MAX_FRAME_SLOTS: u32 = 1 << 18;

wgsl_struct! {
    /// The parameters of the frame's kernels (touch, allocate, integrate), read from a storage
    /// buffer (see [`ParamsBuffer::storage`]).
    pub(crate) struct Params {
        /// the frame's camera-to-world rows, f32 (touch)
        t_wc: [[f32; 4]; 3],
        /// world-to-camera rows, inverted in f64, then rounded (integrate)
        t_cw: [[f32; 4]; 3],
        /// fx, fy, cx, cy
        intr: [f32; 4],
        /// voxel size, truncation, depth min, depth max
        vol: [f32; 4],
        /// weight cap, 0, 0, 0
        cap: [f32; 4],
        /// width, height, flags (F_*), frame number
        frame: [u32; 4],
        /// block table capacity - 1, block budget, candidate set capacity - 1, keys in keys_in
        table: [u32; 4],
        /// atlas blocks per slice, 0, 0, 0
        atlas: [u32; 4],
    }
}

wgsl_struct! {
    /// The volume's counters (`counts` in the shader): the volume's, kept across frames, then the
    /// frame's, cleared before each frame ([`Counts::FRAME_START`]).
    pub(crate) struct Counts {
        /// atlas slots handed out (clamped to the budget after a frame's allocation)
        allocated: Atomic<u32>,
        /// slots handed out whose key found no table slot (never used)
        lost: Atomic<u32>,
        /// distinct blocks of the frame's bands
        touched: Atomic<u32>,
        /// blocks not in the volume, in the frame's candidate set
        candidates: Atomic<u32>,
        /// blocks allocated this frame
        new_blocks: Atomic<u32>,
        /// candidates refused (budget full, or no table slot)
        refused: Atomic<u32>,
        /// blocks in the active list (integrated)
        active_blocks: Atomic<u32>,
        /// pixels whose band reached outside the key range
        out_of_range: Atomic<u32>,
        /// probes that found no slot within MAX_PROBES
        overflow: Atomic<u32>,
        /// voxels updated
        voxels: Atomic<u32>,
    }
}

impl Counts {
    /// Byte offset of the frame's counters.
    const FRAME_START: u64 = offset_of!(Counts, touched) as u64;
    const BYTES: u64 = size_of::<Counts>() as u64;
}

fn interface() -> Interface {
    Interface::of::<Params>().and::<Counts>().constants(TABLE).constants(FLAGS)
}

/// `shaders/fusion_integrate.wgsl`: touch, touch_list, prepare_alloc, allocate,
/// prepare_integrate, integrate.
pub static SHADER: Shader = Shader { name: "fusion_integrate", source: include_str!("../../../shaders/fusion_integrate.wgsl"), interface };

/// Slots of the frame's candidate set for a budget: twice the budget, a power of two, in
/// `MIN_FRAME_SLOTS ..= MAX_FRAME_SLOTS`.
pub(super) fn frame_capacity_for(budget: u32) -> u32 {
    (2 * budget.min(MAX_FRAME_SLOTS / 2)).next_power_of_two().clamp(MIN_FRAME_SLOTS, MAX_FRAME_SLOTS)
}

/// Device bytes of the frame stage for a budget: the active list (4 B a block), the candidate
/// set (8 B a slot) and the counters.
pub(super) fn stage_bytes(budget: u32, frame_capacity: u32) -> u64 {
    4 * budget as u64 + 8 * frame_capacity as u64 + Counts::BYTES
}

/// Bytes of the indirect dispatch arguments (allocate's, then integrate's).
pub(super) const ARGS_BYTES: u64 = 32;

/// What one frame did, read back after its submission.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameReport {
    /// Distinct blocks the frame's truncation bands cover (within the key range).
    pub touched: usize,
    /// Blocks newly allocated.
    pub allocated: usize,
    /// New blocks not allocated: the budget was reached (or, see `overflow`, no table slot was
    /// found). Their part of the surface is not fused; nothing else is affected.
    pub refused: usize,
    /// Blocks integrated: `touched - refused`.
    pub active: usize,
    /// Voxels whose tsdf / weight / colour were updated.
    pub voxels_updated: usize,
    /// Pixels whose band reached outside the key range (`[-512, 512)` blocks an axis); the part
    /// outside is not fused.
    pub out_of_range_pixels: usize,
    /// Block requests that found no slot within [`super::MAX_PROBES`] (the frame's candidate set
    /// or the block table is too full): those blocks are not fused this frame. 0 unless the
    /// frame wants far more new blocks than the budget.
    pub overflow: usize,
    /// Blocks in the volume after the frame.
    pub blocks: usize,
    /// Device time of the frame's stages (touch, allocate, integrate) in ms, when profiling is
    /// on and the device has timestamps.
    pub stage_ms: Option<[f64; 3]>,
}

impl FrameReport {
    /// The counts of the allocation ([`AllocationReport`], as the oracle reports them).
    pub fn allocation(&self) -> AllocationReport {
        AllocationReport { touched: self.touched, allocated: self.allocated, refused: self.refused }
    }

    /// A message for the user when the frame was not fused whole, else `None`.
    pub fn warning(&self) -> Option<String> {
        let mut parts = Vec::new();
        if self.refused > 0 {
            parts.push(format!("the block budget is full: {} new blocks not allocated (their surface is not fused); raise the block budget", self.refused));
        }
        if self.out_of_range_pixels > 0 {
            parts.push(format!("{} pixels reach outside the volume's range of +-512 blocks an axis", self.out_of_range_pixels));
        }
        if self.overflow > 0 {
            parts.push(format!("{} block requests found no slot in the hash table", self.overflow));
        }
        (!parts.is_empty()).then(|| parts.join("; "))
    }
}

/// A frame already on the device (the application's buffers, `STORAGE` usage, row-major
/// `width x height` of the intrinsics): how the stereo pipeline feeds the network's depth
/// without a readback.
#[derive(Clone, Copy)]
pub struct DeviceFrame<'a> {
    /// f32 depth in metres (0, non-finite or outside the depth range: not fused).
    pub depth: &'a wgpu::Buffer,
    /// Colour as RGBA8 u32 (red in the low byte), registered to the depth.
    pub color: Option<&'a wgpu::Buffer>,
    /// f32 per-pixel update weight (not finite or `<= 0`: not fused).
    pub confidence: Option<&'a wgpu::Buffer>,
}

/// Per-size frame resources: host-input buffers, the frame textures and the recorded kernels
/// that use them.
struct FrameInputs {
    width: u32,
    height: u32,
    depth: wgpu::Buffer,
    color: wgpu::Buffer,
    confidence: wgpu::Buffer,
    /// the frame for integration: depth (0: not fused), weight, colour
    textures: [wgpu::TextureView; 3],
    /// touch with the host-input buffers (all three bound; the flags say which are read)
    touch: Dispatch,
    integrate: IndirectDispatch,
}

/// Timestamps of a frame's three stages.
struct StageTimer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    period_ns: f64,
}

/// The frame stage's resources: the candidate set, the active list, the counters, the indirect
/// arguments, the parameters and the kernels recorded once.
pub(super) struct FrameStage {
    /// Slots of the candidate set (a power of two).
    pub capacity: u32,
    /// The candidate set: keys in `[0, capacity)`, the candidate list in `[capacity, 2 capacity)`.
    candidates: wgpu::Buffer,
    active: wgpu::Buffer,
    pub counts: wgpu::Buffer,
    args: wgpu::Buffer,
    report: wgpu::Buffer,
    params: ParamsBuffer<Params>,
    /// A storage buffer bound for absent optional inputs.
    empty: wgpu::Buffer,
    prepare_alloc: Dispatch,
    allocate: IndirectDispatch,
    prepare_integrate: Dispatch,
    inputs: Option<FrameInputs>,
    timer: Option<StageTimer>,
    /// The frame number for the stamps (0 is never used).
    frame: u32,
}

/// The kernels' variant on `gpu`.
fn defines(gpu: &Gpu) -> &'static [&'static str] {
    if gpu.use_subgroups() {
        &["SUBGROUPS"]
    } else {
        &[]
    }
}

impl FrameStage {
    /// The frame stage of a volume of `budget` blocks on `table`; the kernels that do not
    /// depend on the frame's size are recorded here.
    pub fn new(gpu: &Gpu, budget: u32, table: &BlockTable) -> Result<FrameStage> {
        let capacity = frame_capacity_for(budget);
        let copy_dst = wgpu::BufferUsages::COPY_DST;
        let candidates = storage_buffer(gpu, "fusion candidates", 8 * capacity as u64, copy_dst);
        let active = storage_buffer(gpu, "fusion active blocks", 4 * budget as u64, copy_dst);
        let counts = storage_buffer(gpu, "fusion counters", Counts::BYTES, copy_dst | wgpu::BufferUsages::COPY_SRC);
        let args = storage_buffer(gpu, "fusion indirect args", ARGS_BYTES, wgpu::BufferUsages::INDIRECT | copy_dst);
        let report = readback_buffer(gpu, "fusion report", Counts::BYTES);
        let params = ParamsBuffer::storage(gpu, "fusion frame params");
        let empty = storage_buffer(gpu, "fusion absent input", 4, copy_dst);
        let pipeline = |entry| gpu.pipeline(&SHADER, defines(gpu), entry, &[]);
        let prepare_alloc = {
            let pipeline = pipeline("prepare_alloc")?;
            let bind_group = gpu.bind_group(&pipeline, &[("counts", counts.as_entire_binding()), ("args", args.as_entire_binding())])?;
            Dispatch { pipeline, bind_group, workgroups: [1, 1, 1] }
        };
        let allocate = {
            let pipeline = pipeline("allocate")?;
            let bind_group = gpu.bind_group(&pipeline, &[
                ("p", params.binding()),
                ("frame_tab", candidates.as_entire_binding()),
                ("counts", counts.as_entire_binding()),
                ("table_rw", table.table.as_entire_binding()),
                ("stamps", table.stamps.as_entire_binding()),
                ("block_keys", table.block_keys.as_entire_binding()),
                ("active_list", active.as_entire_binding()),
                ("occupancy", table.occupancy.as_entire_binding()),
            ])?;
            IndirectDispatch { pipeline, bind_group, args: args.clone(), offset: 0 }
        };
        let prepare_integrate = {
            let pipeline = pipeline("prepare_integrate")?;
            let bind_group = gpu.bind_group(&pipeline, &[("p", params.binding()), ("counts", counts.as_entire_binding()), ("args", args.as_entire_binding())])?;
            Dispatch { pipeline, bind_group, workgroups: [1, 1, 1] }
        };
        Ok(FrameStage { capacity, candidates, active, counts, args, report, params, empty, prepare_alloc, allocate, prepare_integrate, inputs: None, timer: None, frame: 0 })
    }

    /// Device bytes of the per-frame inputs and textures at the last frame's size.
    pub fn frame_bytes(&self) -> u64 {
        self.inputs.as_ref().map_or(0, |f| 24 * f.width as u64 * f.height as u64)
    }
}

impl FrameStage {
    /// Times the stages of each frame with device timestamps ([`FrameReport::stage_ms`]) when
    /// the device has them.
    pub fn set_profiling(&mut self, gpu: &Gpu, on: bool) {
        if !on || !gpu.features.timestamps {
            self.timer = None;
            return;
        }
        self.timer = Some(StageTimer {
            set: gpu.device.create_query_set(&wgpu::QuerySetDescriptor { label: Some("fusion stages"), ty: wgpu::QueryType::Timestamp, count: 6 }),
            resolve: gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("fusion stages"),
                size: 48,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            readback: readback_buffer(gpu, "fusion stages readback", 48),
            period_ns: gpu.queue.get_timestamp_period() as f64,
        });
    }

    /// A frame from host slices into `st` ([`crate::fusion::Volume::integrate`]).
    pub fn integrate(&mut self, gpu: &Gpu, st: &Storage, frame: &DepthFrame, k: &Intrinsics, pose: &Pose) -> Result<FrameReport> {
        k.validate()?;
        pose.validate()?;
        frame.check(k)?;
        self.frame_inputs(gpu, st, k.width, k.height)?;
        let inputs = self.inputs.as_ref().expect("frame inputs were just made");
        let q = &gpu.queue;
        q.write_buffer(&inputs.depth, 0, bytemuck::cast_slice(frame.depth));
        let mut flags = 0;
        if let Some(c) = frame.color {
            let packed: Vec<u32> = c.iter().map(|&c| pack_rgb(c)).collect();
            q.write_buffer(&inputs.color, 0, bytemuck::cast_slice(&packed));
            flags |= F_COLOR;
        }
        if let Some(c) = frame.confidence {
            q.write_buffer(&inputs.confidence, 0, bytemuck::cast_slice(c));
            flags |= F_CONFIDENCE;
        }
        self.run_frame(gpu, st, None, k, pose, flags)
    }

    /// A frame from the application's buffers into `st` ([`crate::fusion::Volume::integrate_device`]).
    pub fn integrate_device(&mut self, gpu: &Gpu, st: &Storage, frame: &DeviceFrame, k: &Intrinsics, pose: &Pose) -> Result<FrameReport> {
        k.validate()?;
        pose.validate()?;
        let need = 4 * k.width as u64 * k.height as u64;
        let check = |what: &str, buf: &wgpu::Buffer| {
            if buf.size() < need || !buf.usage().contains(wgpu::BufferUsages::STORAGE) {
                return Err(Error::shape(
                    "fusion device frame",
                    format!("the {what} buffer has {} bytes and usage {:?}; a {}x{} frame needs {need} bytes with STORAGE usage", buf.size(), buf.usage(), k.width, k.height),
                ));
            }
            Ok(())
        };
        check("depth", frame.depth)?;
        let mut flags = 0;
        if let Some(c) = frame.color {
            check("colour", c)?;
            flags |= F_COLOR;
        }
        if let Some(c) = frame.confidence {
            check("confidence", c)?;
            flags |= F_CONFIDENCE;
        }
        self.frame_inputs(gpu, st, k.width, k.height)?;
        let inputs = self.inputs.as_ref().expect("frame inputs were just made");
        let touch = self.touch(gpu, st, &inputs.textures, frame.depth, frame.color.unwrap_or(&self.empty), frame.confidence.unwrap_or(&self.empty))?;
        self.run_frame(gpu, st, Some(touch), k, pose, flags)
    }

    /// Allocates `blocks` in `st` through the frame's own kernels
    /// ([`crate::fusion::Volume::allocate_blocks`]).
    pub fn allocate_blocks(&mut self, gpu: &Gpu, st: &Storage, blocks: &[[i32; 3]]) -> Result<FrameReport> {
        let keys = blocks
            .iter()
            .map(|&k| pack_key(k).ok_or_else(|| Error::InvalidArgument(format!("block {k:?} is outside the volume's range of [-{KEY_BIAS}, {KEY_BIAS}) an axis"))))
            .collect::<Result<Vec<u32>>>()?;
        if keys.is_empty() {
            return Ok(FrameReport::default());
        }
        let keys_in = storage_buffer(gpu, "fusion keys", 4 * keys.len() as u64, wgpu::BufferUsages::COPY_DST);
        gpu.queue.write_buffer(&keys_in, 0, bytemuck::cast_slice(&keys));
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        self.next_frame(st, &mut enc);
        st.table.sync(&mut enc);
        let k = Intrinsics { fx: 1.0, fy: 1.0, cx: 0.0, cy: 0.0, width: 1, height: 1 };
        self.params.write(gpu, &self.frame_params(st, &k, &Pose::IDENTITY, 0, keys.len() as u32));
        self.begin_frame(&mut enc);
        let pipeline = gpu.pipeline(&SHADER, defines(gpu), "touch_list", &[])?;
        let bind_group = gpu.bind_group(&pipeline, &[
            ("p", self.params.binding()),
            ("keys_in", keys_in.as_entire_binding()),
            ("table_tex", wgpu::BindingResource::TextureView(&st.table.table_view)),
            ("stamps", st.table.stamps.as_entire_binding()),
            ("frame_tab", self.candidates.as_entire_binding()),
            ("active_list", self.active.as_entire_binding()),
            ("counts", self.counts.as_entire_binding()),
        ])?;
        let n = groups(keys.len() as u32, 64);
        let touch = Dispatch { pipeline, bind_group, workgroups: [n.min(65535), n.div_ceil(65535), 1] };
        self.encode_stages(&mut enc, &touch, None);
        self.finish_frame(gpu, st, enc)
    }

    /// The frame kernels' parameters for a frame of `k` at `pose`.
    fn frame_params(&self, st: &Storage, k: &Intrinsics, pose: &Pose, flags: u32, keys: u32) -> Params {
        let p = &st.params;
        let cam = Camera32::from(k);
        let rows = |m: [[f32; 4]; 4]| [m[0], m[1], m[2]];
        Params {
            t_wc: rows(pose.matrix_f32()),
            t_cw: rows(pose.inverse().matrix_f32()),
            intr: [cam.fx, cam.fy, cam.cx, cam.cy],
            vol: [p.voxel_size, p.truncation, p.depth_min, p.depth_max],
            cap: [p.weight_cap, 0.0, 0.0, 0.0],
            frame: [k.width, k.height, flags, self.frame],
            table: [st.table.capacity - 1, p.block_budget, self.capacity - 1, keys],
            atlas: [st.atlas.rows, 0, 0, 0],
        }
    }

    /// The next frame number for the stamps (0 is never used; on wrap-around the stamps are
    /// cleared).
    fn next_frame(&mut self, st: &Storage, enc: &mut wgpu::CommandEncoder) {
        if self.frame == u32::MAX {
            enc.clear_buffer(&st.table.stamps, 0, None);
            self.frame = 0;
        }
        self.frame += 1;
    }

    /// The frame inputs and textures for frames of `w x h`, and the kernels that use them.
    fn frame_inputs(&mut self, gpu: &Gpu, st: &Storage, w: u32, h: u32) -> Result<()> {
        if self.inputs.as_ref().is_some_and(|f| f.width == w && f.height == h) {
            return Ok(());
        }
        let n = w as u64 * h as u64;
        if 4 * n > gpu.limits.max_storage_buffer_binding_size {
            return Err(Error::InvalidArgument(format!("a {w}x{h} frame is over this device's max_storage_buffer_binding_size")));
        }
        let copy_dst = wgpu::BufferUsages::COPY_DST;
        let depth = storage_buffer(gpu, "fusion depth", 4 * n, copy_dst);
        let color = storage_buffer(gpu, "fusion colour", 4 * n, copy_dst);
        let confidence = storage_buffer(gpu, "fusion confidence", 4 * n, copy_dst);
        let texture = |format, label| {
            gpu.device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::STORAGE_BINDING,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        };
        let textures = [
            texture(wgpu::TextureFormat::R32Float, "fusion frame depth"),
            texture(wgpu::TextureFormat::R32Float, "fusion frame weight"),
            texture(wgpu::TextureFormat::R32Uint, "fusion frame colour"),
        ];
        let touch = self.touch(gpu, st, &textures, &depth, &color, &confidence)?;
        let tv = wgpu::BindingResource::TextureView;
        let pipeline = gpu.pipeline(&SHADER, defines(gpu), "integrate", &[])?;
        let [tsdf, weight, colour] = st.voxels.bindings();
        let bind_group = gpu.bind_group(&pipeline, &[
            ("p", self.params.binding()),
            ("counts", self.counts.as_entire_binding()),
            ("active_list", self.active.as_entire_binding()),
            ("block_keys", st.table.block_keys.as_entire_binding()),
            ("frame_depth", tv(&textures[0])),
            ("frame_weight", tv(&textures[1])),
            ("frame_color", tv(&textures[2])),
            tsdf,
            weight,
            colour,
        ])?;
        let integrate = IndirectDispatch { pipeline, bind_group, args: self.args.clone(), offset: 16 };
        self.inputs = Some(FrameInputs { width: w, height: h, depth, color, confidence, textures, touch, integrate });
        Ok(())
    }

    /// The touch kernel on these inputs for frames of the textures' size (the pipeline that
    /// made the bind group goes with it into the dispatch: a layout derived from one pipeline
    /// binds to that pipeline only).
    fn touch(&self, gpu: &Gpu, st: &Storage, frame: &[wgpu::TextureView; 3], depth: &wgpu::Buffer, color: &wgpu::Buffer, confidence: &wgpu::Buffer) -> Result<Dispatch> {
        let tv = wgpu::BindingResource::TextureView;
        let pipeline = gpu.pipeline(&SHADER, defines(gpu), "touch", &[])?;
        let size = frame[0].texture().size();
        let workgroups = [groups(size.width.div_ceil(TOUCH_TILE), 8), groups(size.height.div_ceil(TOUCH_TILE), 8), 1];
        let bind_group = gpu.bind_group(&pipeline, &[
            ("p", self.params.binding()),
            ("depth_in", depth.as_entire_binding()),
            ("color_in", color.as_entire_binding()),
            ("conf_in", confidence.as_entire_binding()),
            ("frame_depth_out", tv(&frame[0])),
            ("frame_weight_out", tv(&frame[1])),
            ("frame_color_out", tv(&frame[2])),
            ("table_tex", tv(&st.table.table_view)),
            ("stamps", st.table.stamps.as_entire_binding()),
            ("frame_tab", self.candidates.as_entire_binding()),
            ("active_list", self.active.as_entire_binding()),
            ("counts", self.counts.as_entire_binding()),
        ])?;
        Ok(Dispatch { pipeline, bind_group, workgroups })
    }

    fn run_frame(&mut self, gpu: &Gpu, st: &Storage, touch: Option<Dispatch>, k: &Intrinsics, pose: &Pose, flags: u32) -> Result<FrameReport> {
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        self.next_frame(st, &mut enc);
        st.table.sync(&mut enc);
        self.params.write(gpu, &self.frame_params(st, k, pose, flags, 0));
        self.begin_frame(&mut enc);
        let inputs = self.inputs.as_ref().expect("frame inputs exist");
        self.encode_stages(&mut enc, touch.as_ref().unwrap_or(&inputs.touch), Some(&inputs.integrate));
        self.finish_frame(gpu, st, enc)
    }

    /// Clears the frame's counters and candidate set.
    fn begin_frame(&self, enc: &mut wgpu::CommandEncoder) {
        enc.clear_buffer(&self.candidates, 0, Some(4 * self.capacity as u64));
        enc.clear_buffer(&self.counts, Counts::FRAME_START, Some(Counts::BYTES - Counts::FRAME_START));
    }

    /// The three stages, each its own compute pass (timed when profiling).
    fn encode_stages(&self, enc: &mut wgpu::CommandEncoder, touch: &Dispatch, integrate: Option<&IndirectDispatch>) {
        touch.encode(&mut self.stage_pass(enc, 0));
        {
            let mut p = self.stage_pass(enc, 1);
            self.prepare_alloc.encode(&mut p);
            self.allocate.encode(&mut p);
            self.prepare_integrate.encode(&mut p);
        }
        let mut p = self.stage_pass(enc, 2);
        if let Some(i) = integrate {
            i.encode(&mut p);
        }
    }

    fn stage_pass<'e>(&self, enc: &'e mut wgpu::CommandEncoder, stage: u32) -> wgpu::ComputePass<'e> {
        let timestamp_writes = self.timer.as_ref().map(|t| wgpu::ComputePassTimestampWrites {
            query_set: &t.set,
            beginning_of_pass_write_index: Some(2 * stage),
            end_of_pass_write_index: Some(2 * stage + 1),
        });
        enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("fusion"), timestamp_writes })
    }

    /// Submits, reads the counters back and makes the report.
    fn finish_frame(&mut self, gpu: &Gpu, st: &Storage, mut enc: wgpu::CommandEncoder) -> Result<FrameReport> {
        enc.copy_buffer_to_buffer(&self.counts, 0, &self.report, 0, Counts::BYTES);
        if let Some(t) = &self.timer {
            enc.resolve_query_set(&t.set, 0..6, &t.resolve, 0);
            enc.copy_buffer_to_buffer(&t.resolve, 0, &t.readback, 0, 48);
        }
        gpu.queue.submit([enc.finish()]);
        let c: Counts = bytemuck::pod_read_unaligned(&map_read(gpu, &self.report)?[..Counts::BYTES as usize]);
        let stage_ms = match &self.timer {
            Some(t) => {
                let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&map_read(gpu, &t.readback)?);
                Some([0, 1, 2].map(|i| ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * t.period_ns * 1e-6))
            }
            None => None,
        };
        if c.new_blocks.0 > 0 {
            st.table.changed();
        }
        Ok(FrameReport {
            touched: c.touched.0 as usize,
            allocated: c.new_blocks.0 as usize,
            refused: c.refused.0 as usize,
            active: c.active_blocks.0 as usize,
            voxels_updated: c.voxels.0 as usize,
            out_of_range_pixels: c.out_of_range.0 as usize,
            overflow: c.overflow.0 as usize,
            blocks: c.allocated.0 as usize - c.lost.0 as usize,
            stage_ms,
        })
    }

    /// The atlas slots handed out so far, read back (the slots [`super::readback`] reads).
    /// Blocks.
    pub fn slots_used(&self, gpu: &Gpu) -> Result<u32> {
        let c: Counts = bytemuck::pod_read_unaligned(&read_buffer(gpu, &self.counts, Counts::BYTES)?);
        Ok(c.allocated.0)
    }
}
