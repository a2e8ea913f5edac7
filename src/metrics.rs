//! Disparity accuracy metrics.
//!
//! Over a set of pixels, with error e = |pred - gt|:
//! * **EPE**: mean of e (pixels).
//! * **D1** (KITTI rule): percentage of pixels with e > 3 px **and** e > 5 % of gt.
//! * **bad-N** (N = 1, 2, 3, 4): percentage of pixels with e > N px.
//! * **RMSE**: sqrt(mean of e^2) (pixels).
//!
//! A pixel counts when its ground truth is valid (finite and > 0) and, when a validity mask
//! is given, the mask is true there: that is the **All** set. **Noc** is the All set
//! intersected with a non-occluded mask, when the dataset has one. A non-finite prediction
//! counts as disparity 0 (so its error is the ground truth).
//!
//! [`PixelStats`] holds sums, so results over many pairs are combined exactly.
//! [`Accumulator`] keeps one [`PairRow`] per pair (metrics of that pair alone) and a
//! [`Summary`] whose `all` / `noc` are **pixel-weighted** (every valid pixel of the dataset
//! counts once, as in the KITTI development kit), with the unweighted mean over pairs of the
//! per-pair metrics alongside (`all_pair_mean` / `noc_pair_mean`).

use crate::error::{Error, Result};
use serde::Serialize;

/// The bad-N thresholds, in pixels.
pub const BAD_THRESHOLDS: [f32; 4] = [1.0, 2.0, 3.0, 4.0];

/// Error sums over a set of pixels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PixelStats {
    pub pixels: u64,
    pub sum_abs: f64,
    pub sum_sq: f64,
    pub d1_count: u64,
    /// Pixels with error over 1, 2, 3 and 4 px.
    pub bad_count: [u64; 4],
}

impl PixelStats {
    /// Adds one pixel (the ground truth is assumed valid).
    pub fn add(&mut self, pred: f32, gt: f32) {
        let p = if pred.is_finite() { pred } else { 0.0 };
        let e = (p as f64 - gt as f64).abs();
        self.pixels += 1;
        self.sum_abs += e;
        self.sum_sq += e * e;
        if e > 3.0 && e > 0.05 * gt as f64 {
            self.d1_count += 1;
        }
        for (c, &t) in self.bad_count.iter_mut().zip(BAD_THRESHOLDS.iter()) {
            if e > t as f64 {
                *c += 1;
            }
        }
    }

    pub fn merge(&mut self, o: &PixelStats) {
        self.pixels += o.pixels;
        self.sum_abs += o.sum_abs;
        self.sum_sq += o.sum_sq;
        self.d1_count += o.d1_count;
        for (a, b) in self.bad_count.iter_mut().zip(o.bad_count.iter()) {
            *a += b;
        }
    }

    /// The metrics, `None` when no pixel was counted.
    pub fn metrics(&self) -> Option<Metrics> {
        if self.pixels == 0 {
            return None;
        }
        let n = self.pixels as f64;
        let pct = |c: u64| 100.0 * c as f64 / n;
        Some(Metrics {
            pixels: self.pixels,
            epe: self.sum_abs / n,
            d1: pct(self.d1_count),
            bad1: pct(self.bad_count[0]),
            bad2: pct(self.bad_count[1]),
            bad3: pct(self.bad_count[2]),
            bad4: pct(self.bad_count[3]),
            rmse: (self.sum_sq / n).sqrt(),
        })
    }
}

/// Metrics over a pixel set: EPE and RMSE in pixels, D1 and bad-N in percent.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Metrics {
    pub pixels: u64,
    pub epe: f64,
    pub d1: f64,
    pub bad1: f64,
    pub bad2: f64,
    pub bad3: f64,
    pub bad4: f64,
    pub rmse: f64,
}

impl Metrics {
    /// Names of the CSV columns of [`Metrics::csv_values`].
    pub const CSV_COLUMNS: [&'static str; 8] = ["pixels", "epe", "d1", "bad1", "bad2", "bad3", "bad4", "rmse"];

    pub fn csv_values(&self) -> [String; 8] {
        [
            self.pixels.to_string(),
            format!("{:.6}", self.epe),
            format!("{:.6}", self.d1),
            format!("{:.6}", self.bad1),
            format!("{:.6}", self.bad2),
            format!("{:.6}", self.bad3),
            format!("{:.6}", self.bad4),
            format!("{:.6}", self.rmse),
        ]
    }

    fn mean_of(ms: &[Metrics]) -> Option<Metrics> {
        if ms.is_empty() {
            return None;
        }
        let k = ms.len() as f64;
        let avg = |f: fn(&Metrics) -> f64| ms.iter().map(f).sum::<f64>() / k;
        Some(Metrics {
            pixels: ms.iter().map(|m| m.pixels).sum(),
            epe: avg(|m| m.epe),
            d1: avg(|m| m.d1),
            bad1: avg(|m| m.bad1),
            bad2: avg(|m| m.bad2),
            bad3: avg(|m| m.bad3),
            bad4: avg(|m| m.bad4),
            rmse: avg(|m| m.rmse),
        })
    }
}

/// Stats of one pair on the All set and, when a non-occluded mask was given, the Noc set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PairStats {
    pub all: PixelStats,
    pub noc: Option<PixelStats>,
}

fn check_len(what: &str, len: usize, n: usize) -> Result<()> {
    if len != n {
        return Err(Error::shape("metrics", format!("{what} has {len} pixels, ground truth has {n}")));
    }
    Ok(())
}

/// Evaluates a predicted disparity against the ground truth (both row-major, same size).
/// `valid` restricts the All set further (true = evaluate); `noc` is the non-occluded mask
/// (true = not occluded) and gives the Noc set. Fails when the lengths differ.
pub fn evaluate(pred: &[f32], gt: &[f32], valid: Option<&[bool]>, noc: Option<&[bool]>) -> Result<PairStats> {
    let n = gt.len();
    check_len("prediction", pred.len(), n)?;
    if let Some(m) = valid {
        check_len("validity mask", m.len(), n)?;
    }
    if let Some(m) = noc {
        check_len("non-occluded mask", m.len(), n)?;
    }
    let mut all = PixelStats::default();
    let mut nocs = noc.map(|_| PixelStats::default());
    for i in 0..n {
        let g = gt[i];
        if !(g.is_finite() && g > 0.0) || valid.is_some_and(|m| !m[i]) {
            continue;
        }
        all.add(pred[i], g);
        if let (Some(s), Some(m)) = (nocs.as_mut(), noc) {
            if m[i] {
                s.add(pred[i], g);
            }
        }
    }
    Ok(PairStats { all, noc: nocs })
}

/// One row of the per-pair table: that pair's metrics (`None` where its set is empty or,
/// for `noc`, where the pair has no non-occluded mask).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairRow {
    pub name: String,
    pub all: Option<Metrics>,
    pub noc: Option<Metrics>,
}

/// The dataset summary (see the module doc for the weighting).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub pairs: usize,
    /// Pairs that had a non-occluded mask.
    pub noc_pairs: usize,
    /// Always "pixel": `all` and `noc` pool the pixels of every pair.
    pub weighting: &'static str,
    pub all: Option<Metrics>,
    pub noc: Option<Metrics>,
    /// Unweighted mean over pairs of the per-pair metrics (`pixels` is the total).
    pub all_pair_mean: Option<Metrics>,
    pub noc_pair_mean: Option<Metrics>,
}

/// Per-pair rows and pooled sums over a dataset.
#[derive(Clone, Debug, Default)]
pub struct Accumulator {
    rows: Vec<PairRow>,
    all: PixelStats,
    noc: PixelStats,
    noc_pairs: usize,
}

/// Serialisable report: the rows and the summary.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    pub pairs: Vec<PairRow>,
    pub summary: Summary,
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

impl Accumulator {
    pub fn new() -> Accumulator {
        Accumulator::default()
    }

    /// Adds a pair's stats and returns its row.
    pub fn add(&mut self, name: impl Into<String>, stats: &PairStats) -> &PairRow {
        self.all.merge(&stats.all);
        if let Some(n) = &stats.noc {
            self.noc.merge(n);
            self.noc_pairs += 1;
        }
        self.rows.push(PairRow {
            name: name.into(),
            all: stats.all.metrics(),
            noc: stats.noc.and_then(|s| s.metrics()),
        });
        self.rows.last().unwrap()
    }

    /// [`evaluate`] then [`Accumulator::add`].
    pub fn evaluate(
        &mut self,
        name: impl Into<String>,
        pred: &[f32],
        gt: &[f32],
        valid: Option<&[bool]>,
        noc: Option<&[bool]>,
    ) -> Result<&PairRow> {
        let s = evaluate(pred, gt, valid, noc)?;
        Ok(self.add(name, &s))
    }

    pub fn rows(&self) -> &[PairRow] {
        &self.rows
    }

    /// Pooled sums over all pairs (All set, Noc set).
    pub fn totals(&self) -> (PixelStats, PixelStats) {
        (self.all, self.noc)
    }

    pub fn summary(&self) -> Summary {
        let alls: Vec<Metrics> = self.rows.iter().filter_map(|r| r.all).collect();
        let nocs: Vec<Metrics> = self.rows.iter().filter_map(|r| r.noc).collect();
        Summary {
            pairs: self.rows.len(),
            noc_pairs: self.noc_pairs,
            weighting: "pixel",
            all: self.all.metrics(),
            noc: if self.noc_pairs > 0 { self.noc.metrics() } else { None },
            all_pair_mean: Metrics::mean_of(&alls),
            noc_pair_mean: Metrics::mean_of(&nocs),
        }
    }

    pub fn report(&self) -> Report {
        Report { pairs: self.rows.clone(), summary: self.summary() }
    }

    /// The report as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(&self.report()).expect("metrics serialise")
    }

    /// CSV: a header, one line per pair and per set (`name,set,pixels,epe,...`, set = `all`
    /// or `noc`; empty sets are left out), then the pixel-weighted summary lines under the
    /// name `SUMMARY`.
    pub fn to_csv(&self) -> String {
        let mut out = String::from("name,set,");
        out.push_str(&Metrics::CSV_COLUMNS.join(","));
        out.push('\n');
        let mut line = |name: &str, set: &str, m: &Metrics| {
            out.push_str(&csv_field(name));
            out.push(',');
            out.push_str(set);
            out.push(',');
            out.push_str(&m.csv_values().join(","));
            out.push('\n');
        };
        for r in &self.rows {
            if let Some(m) = &r.all {
                line(&r.name, "all", m);
            }
            if let Some(m) = &r.noc {
                line(&r.name, "noc", m);
            }
        }
        let s = self.summary();
        if let Some(m) = &s.all {
            line("SUMMARY", "all", m);
        }
        if let Some(m) = &s.noc {
            line("SUMMARY", "noc", m);
        }
        out
    }
}

/// The left-right check: for each left pixel `x` with disparity `dL`, how far the right view's
/// disparity at its match `x - dL` (`dR` sampled linearly along the row) is from it,
/// `|dL - dR(x - dL)|` px, for a left and right disparity map (`w * h` each, row-major, px);
/// infinite where the match falls outside `[0, w - 1]` or either value is not finite. Pixels
/// over a threshold (a pixel or two) are occluded or wrong in one of the views.
pub fn lr_discrepancy(left: &[f32], right: &[f32], w: usize) -> Vec<f32> {
    let mut out = vec![f32::INFINITY; left.len()];
    for_each_lr_match(left, right, w, |i, e| {
        if e.is_finite() {
            out[i] = e as f32;
        }
    });
    out
}

/// `f(i, |dL - dR(x - dL)|)` (in f64) for each left pixel `i` whose match `x - dL` lies in
/// `[0, w - 1]` (`dR` sampled linearly along the row): what [`lr_discrepancy`] and the
/// automatic scale's [`crate::engine::lr_consistency`] are made of.
pub(crate) fn for_each_lr_match(left: &[f32], right: &[f32], w: usize, mut f: impl FnMut(usize, f64)) {
    if w == 0 {
        return;
    }
    for (y, (row_l, row_r)) in left.chunks_exact(w).zip(right.chunks_exact(w)).enumerate() {
        for (x, &dl) in row_l.iter().enumerate() {
            let xr = x as f64 - dl as f64;
            if !(xr >= 0.0 && xr <= (w - 1) as f64) {
                continue;
            }
            let x0 = xr.floor() as usize;
            let x1 = (x0 + 1).min(w - 1);
            let t = xr - x0 as f64;
            let v = row_r[x0] as f64 * (1.0 - t) + row_r[x1] as f64 * t;
            f(y * w + x, (dl as f64 - v).abs());
        }
    }
}
