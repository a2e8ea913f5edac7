//! The automatic scale ([`Engine::with_auto_scale`]): the network runs at the candidate scales
//! that fit, to d3 first; the one whose two views agree best (left-right consistency of d3) is
//! kept and only that one's refinement runs.

use super::{check_pair, Engine, InferOptions, Output, SCALE_RANGE};
use super::cached::{Part, Readout};
use crate::error::{Error, Result};
use crate::io::RgbImage;
use crate::model::GraphOutput;

/// The scales the automatic choice ([`Engine::with_auto_scale`]) tries, as multiples of the
/// engine's scale, in order; the first always runs.
pub const AUTO_SCALES: [f32; 2] = [1.0, 1.5];
/// The automatic choice runs a candidate `s` only when `s` times this quantile of the first
/// candidate's answer stays at or under the model's maxdisp minus [`AUTO_MARGIN`].
pub const AUTO_QUANTILE: f32 = 0.995;
/// Pixels under maxdisp that a candidate's enlarged disparities must keep free (one plane of
/// the cost volume).
pub const AUTO_MARGIN: f32 = 4.0;

/// The automatic scale's criterion: the mean over the left pixels whose match `x - dL` lies
/// in `[0, w - 1]` of `|dL - dR(x - dL)|` (`dR` sampled linearly along the row), for a left
/// and right disparity map (`w * h` each, row-major, px); infinite when no pixel counts.
/// `weights-tools/drnet_tools/engine_ops.py: lr_consistency` mirrors it.
pub fn lr_consistency(left: &[f32], right: &[f32], w: usize) -> f32 {
    let (mut sum, mut n) = (0.0f64, 0u64);
    crate::metrics::for_each_lr_match(left, right, w, |_, e| {
        sum += e;
        n += 1;
    });
    if n == 0 { f32::INFINITY } else { (sum / n as f64) as f32 }
}

/// The value of rank `floor(q (n - 1))` among `values` sorted (NaN last); 0 for none.
pub(super) fn lower_quantile(values: &[f32], q: f32) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    let k = ((q as f64) * (v.len() - 1) as f64).floor() as usize;
    *v.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
}

impl Engine {
    /// [`Engine::infer_async`] with the automatic scale: the candidates of [`AUTO_SCALES`] that
    /// fit, the one whose d3 is the most consistent between the two views kept.
    pub(super) async fn infer_auto(&self, left: &RgbImage, right: &RgbImage, opts: &InferOptions) -> Result<Output> {
        let (h, w) = check_pair(left, right)?;
        let plane = (h * w) as usize;
        let run = async |scale: f32| -> Result<(f32, Output)> {
            let (out, d3) = self.infer_at(left, right, opts, scale, true).await?;
            let d3 = d3.ok_or_else(|| Error::Gpu("no d3 read back".into()))?;
            Ok((lr_consistency(&d3[..plane], &d3[plane..], w as usize), out))
        };
        let mut best = run(self.scale).await?;
        let top = best.1.range_top();
        let mut trials = vec![(self.scale, best.0)];
        let gopts = self.graph_options_for(opts);
        for m in &AUTO_SCALES[1..] {
            let scale = m * self.scale;
            // the enlarged pair's disparities must stay inside the network's range, and the
            // run must fit (a candidate that does not is left out)
            if m * top > self.disparity_limit() || !SCALE_RANGE.contains(&scale) || self.check_need(h, w, gopts, scale, self.freed_for(h, w, gopts, scale)).is_err() {
                continue;
            }
            if !self.net.config.refinement {
                let (lr, out) = run(scale).await?;
                trials.push((scale, lr));
                if lr < best.0 {
                    best = (lr, out);
                }
                continue;
            }
            // the choice reads d3 only: the refinement runs for the candidate kept
            let d3 = Readout::Graph(GraphOutput::Disp3);
            let (staged, run_id) = self.with_cached(h, w, gopts, scale, |c| {
                let id = self.run_part(c, Some((left, right)), &[d3], Part::ToD3)?;
                Ok((c.crops[&d3].0.stage(&self.gpu)?, id))
            })?;
            let d3 = staged.read_async(&self.gpu).await?;
            let lr = lr_consistency(&d3[..plane], &d3[plane..], w as usize);
            trials.push((scale, lr));
            if lr < best.0 {
                best = (lr, self.answer(left, right, opts, scale, false, Some((d3, run_id))).await?.0);
            }
        }
        let mut out = best.1;
        out.scale_trials = trials;
        Ok(out)
    }

    /// The largest disparity the network's answers may reach, as it sees them (px at the
    /// scale it runs at), with [`AUTO_MARGIN`] to spare: maxdisp minus the margin.
    pub fn disparity_limit(&self) -> f32 {
        self.net.config.maxdisp as f32 - AUTO_MARGIN
    }
}
