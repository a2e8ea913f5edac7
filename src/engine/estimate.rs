//! What a run will cost before it runs ([`Engine::estimate`]): the device memory of its plan
//! and a time scaled from a calibration run at a small size on the same device.

use super::{Engine, InferOptions};
use crate::error::Result;
use crate::io::RgbImage;
use crate::ops::check::seeded;

/// The calibration pair's largest size (height, width; a smaller pair is its own calibration):
/// small enough to run in a second or two on a CPU adapter, large enough that the per-dispatch
/// overheads do not dominate.
pub const CALIBRATION_SIZE: (u32, u32) = (128, 192);

/// [`Engine::estimate`]'s answer.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// Multiply-accumulates of one network run at the engine's scale.
    pub macs: u64,
    /// Seconds of one such run: the calibration run's time times the ratio of the work.
    pub seconds: f64,
    /// Seconds when the automatic scale also runs its second candidate (1 + 1.5^2 runs);
    /// `seconds` without the automatic scale.
    pub seconds_max: f64,
    /// Device memory of the run's plan (on a CPU adapter, host memory).
    pub device_bytes: u64,
    /// The calibration: its pair's size (height, width), its network's multiply-accumulates
    /// and the seconds of its second run (the first compiles the pipelines).
    pub calibration: ((u32, u32), u64, f64),
}

impl Engine {
    /// What a run on an `h x w` pair will cost on this device: the plan's device memory, and a
    /// time scaled from two runs of a seeded pair of [`CALIBRATION_SIZE`] (the second timed) by
    /// the ratio of the networks' multiply-accumulates. On lavapipe the time per
    /// multiply-accumulate falls with the size, so the figure errs long. Builds the graph of
    /// the `h x w` pair, which the run then uses.
    pub fn estimate(&self, h: u32, w: u32, opts: &InferOptions) -> Result<Estimate> {
        let gopts = self.graph_options_for(opts);
        let device_bytes = self.need_at(h, w, gopts, self.scale)?.bytes();
        let (ch, cw) = (CALIBRATION_SIZE.0.min(h), CALIBRATION_SIZE.1.min(w));
        let n = (ch * cw) as usize * 3;
        let pair: Vec<RgbImage> = (0..2u64)
            .map(|s| RgbImage { width: cw as usize, height: ch as usize, data: seeded(90 + s, n).iter().map(|v| 0.5 + 0.4 * v).collect() })
            .collect();
        let (macs_small, seconds_small) = self.with_cached(ch, cw, gopts, self.scale, |c| {
            let mut t = 0.0;
            for _ in 0..2 {
                let t0 = web_time::Instant::now();
                self.run(c, &pair[0], &pair[1], &[])?;
                self.gpu.wait()?;
                t = t0.elapsed().as_secs_f64();
            }
            Ok((c.graph.macs(), t))
        })?;
        let macs = self.with_cached(h, w, gopts, self.scale, |c| Ok(c.graph.macs()))?;
        let seconds = seconds_small * macs as f64 / macs_small.max(1) as f64;
        let runs = if self.auto_scale { 1.0 + super::AUTO_SCALES[1..].iter().map(|m| m * m).sum::<f32>() as f64 } else { 1.0 };
        Ok(Estimate { macs, seconds, seconds_max: seconds * runs, device_bytes, calibration: ((ch, cw), macs_small, seconds_small) })
    }
}
