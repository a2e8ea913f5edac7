//! Camera trajectories: TUM files and the absolute trajectory error.
//!
//! A TUM trajectory file has one pose per line, `timestamp tx ty tz qx qy qz qw` (seconds,
//! metres, a unit quaternion; camera-to-world), separated by spaces (commas are accepted
//! too); `#` starts a comment and blank lines are skipped. [`read_tum`] normalises each
//! quaternion and fails, naming the file and the line, on a line with the wrong number of
//! values, a value that is not a number, a non-finite value or a zero quaternion.
//! [`write_tum`] prints every value in the shortest form that reads back exactly (Rust's
//! `{:?}`: `1000.033333`, `0.5`, `5.2e-17`).
//!
//! The absolute trajectory error ([`ate`]) follows the TUM RGB-D benchmark's
//! `evaluate_ate.py`: poses are matched by timestamp ([`associate`]), the estimated
//! positions are aligned to the ground-truth ones by the rigid transform (rotation and
//! translation, no scale) that minimises the squared distances (Horn's closed form,
//! [`align_rigid`]), and the error is the RMSE of the remaining position differences.

use super::camera::Pose;
use crate::error::{Error, Result};
use crate::io::write_bytes_atomic;
use serde::Serialize;
use std::path::Path;

/// TUM's `associate.py` default: frames more than 20 ms apart are not matched.
pub const DEFAULT_MAX_DT: f64 = 0.02;

/// A pose at a time (seconds).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StampedPose {
    pub timestamp: f64,
    pub pose: Pose,
}

fn ds_err(path: &Path, message: impl Into<String>) -> Error {
    Error::Dataset { path: path.to_path_buf(), message: message.into() }
}

/// Parses the text of a TUM trajectory file (see the module doc); `path` is for the
/// messages. Poses keep the file's order.
pub fn parse_tum(text: &str, path: &Path) -> Result<Vec<StampedPose>> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let at = format!("line {}", n + 1);
        let tok: Vec<&str> = line.split(|c: char| c.is_whitespace() || c == ',').filter(|t| !t.is_empty()).collect();
        if tok.len() != 8 {
            return Err(ds_err(path, format!("{at}: {} values, a TUM pose line has 8: timestamp tx ty tz qx qy qz qw", tok.len())));
        }
        let mut v = [0.0f64; 8];
        for (k, t) in tok.iter().enumerate() {
            v[k] = t.parse().map_err(|_| ds_err(path, format!("{at}: '{t}' is not a number")))?;
        }
        if let Some(k) = v.iter().position(|x| !x.is_finite()) {
            let what = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"][k];
            return Err(ds_err(path, format!("{at}: {what} is {}, a pose must be finite", tok[k])));
        }
        let pose = Pose::from_quaternion([v[1], v[2], v[3]], [v[4], v[5], v[6], v[7]])
            .map_err(|_| ds_err(path, format!("{at}: the quaternion ({}, {}, {}, {}) is zero", v[4], v[5], v[6], v[7])))?;
        out.push(StampedPose { timestamp: v[0], pose });
    }
    Ok(out)
}

/// Reads a TUM trajectory file (see the module doc).
pub fn read_tum(path: impl AsRef<Path>) -> Result<Vec<StampedPose>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| ds_err(path, format!("cannot read the trajectory: {e}")))?;
    parse_tum(&text, path)
}

/// The text of a TUM trajectory file, with a header comment.
pub fn format_tum(traj: &[StampedPose]) -> String {
    let mut s = String::from("# camera-to-world poses\n# timestamp tx ty tz qx qy qz qw\n");
    for p in traj {
        let t = p.pose.t;
        let q = p.pose.quaternion();
        s.push_str(&format!("{:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?}\n", p.timestamp, t[0], t[1], t[2], q[0], q[1], q[2], q[3]));
    }
    s
}

/// Writes a TUM trajectory file. Fails, writing nothing, if a pose or time is not finite.
pub fn write_tum(path: impl AsRef<Path>, traj: &[StampedPose]) -> Result<()> {
    if let Some(i) = traj.iter().position(|p| !p.timestamp.is_finite() || p.pose.validate().is_err()) {
        return Err(Error::InvalidArgument(format!("trajectory pose {i} (time {}) is not a finite rigid transform", traj[i].timestamp)));
    }
    write_bytes_atomic(path.as_ref(), format_tum(traj).as_bytes())
}

/// Matches two lists of timestamps as TUM's `associate.py` does: among all pairs at most
/// `max_dt` apart, the closest pairs are taken first, each timestamp used once. Returns
/// `(index in a, index in b)` sorted by the index in `a`. (Ties are broken by the indices,
/// so the result does not depend on the sort.)
pub fn associate(a: &[f64], b: &[f64], max_dt: f64) -> Vec<(usize, usize)> {
    let mut order: Vec<usize> = (0..b.len()).filter(|&j| b[j].is_finite()).collect();
    order.sort_by(|&i, &j| b[i].total_cmp(&b[j]).then(i.cmp(&j)));
    let sorted: Vec<f64> = order.iter().map(|&j| b[j]).collect();
    let mut cand: Vec<(f64, usize, usize)> = Vec::new();
    for (i, &t) in a.iter().enumerate() {
        if !t.is_finite() {
            continue;
        }
        let lo = sorted.partition_point(|&s| s < t - max_dt);
        for k in lo..sorted.len() {
            let d = (sorted[k] - t).abs();
            if sorted[k] > t + max_dt {
                break;
            }
            if d <= max_dt {
                cand.push((d, i, order[k]));
            }
        }
    }
    cand.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let (mut used_a, mut used_b) = (vec![false; a.len()], vec![false; b.len()]);
    let mut out = Vec::new();
    for (_, i, j) in cand {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            out.push((i, j));
        }
    }
    out.sort();
    out
}

/// Eigen-decomposition of a small symmetric matrix by cyclic Jacobi rotations: the
/// eigenvalues and the eigenvectors as the columns of the returned matrix.
#[allow(clippy::needless_range_loop)] // the rotations read as the textbook writes them
fn jacobi_eigen<const N: usize>(mut a: [[f64; N]; N]) -> ([f64; N], [[f64; N]; N]) {
    let mut v = [[0.0; N]; N];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..64 {
        let off: f64 = (0..N).flat_map(|i| (0..N).filter(move |&j| j != i).map(move |j| (i, j))).map(|(i, j)| a[i][j] * a[i][j]).sum();
        let scale: f64 = (0..N).map(|i| a[i][i] * a[i][i]).sum::<f64>() + off;
        if off <= 1e-30 * scale.max(1e-300) {
            break;
        }
        for p in 0..N {
            for q in p + 1..N {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..N {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..N {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut w = [0.0; N];
    for (i, wi) in w.iter_mut().enumerate() {
        *wi = a[i][i];
    }
    (w, v)
}

/// The rigid transform `T` (rotation and translation, no scale) minimising
/// `sum |dst_i - T src_i|^2`, by Horn's quaternion method (J. Opt. Soc. Am. A 4(4), 1987):
/// the rotation is the eigenvector of the largest eigenvalue of Horn's 4x4 matrix built from
/// the cross-covariance of the centred points. Needs at least 3 pairs; with collinear
/// points the rotation about their line is not determined (any minimiser is returned).
pub fn align_rigid(src: &[[f64; 3]], dst: &[[f64; 3]]) -> Result<Pose> {
    if src.len() != dst.len() || src.len() < 3 {
        return Err(Error::InvalidArgument(format!(
            "rigid alignment needs at least 3 point pairs, got {} and {} points",
            src.len(),
            dst.len()
        )));
    }
    if !src.iter().chain(dst).flatten().all(|v| v.is_finite()) {
        return Err(Error::InvalidArgument("rigid alignment of non-finite points".into()));
    }
    let n = src.len() as f64;
    let mean = |p: &[[f64; 3]]| {
        let mut m = [0.0; 3];
        for q in p {
            for k in 0..3 {
                m[k] += q[k] / n;
            }
        }
        m
    };
    let (ms, md) = (mean(src), mean(dst));
    let mut s = [[0.0; 3]; 3];
    for (a, b) in src.iter().zip(dst) {
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += (a[i] - ms[i]) * (b[j] - md[j]);
            }
        }
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let m = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (w, v) = jacobi_eigen(m);
    let best = (0..4).fold(0, |b, i| if w[i] > w[b] { i } else { b });
    // Horn's quaternion is (w, x, y, z)
    let q = [v[1][best], v[2][best], v[3][best], v[0][best]];
    let rot = Pose::from_quaternion([0.0; 3], q)?;
    let r = rot.apply(ms);
    Ok(Pose { r: rot.r, t: [md[0] - r[0], md[1] - r[1], md[2] - r[2]] })
}

/// The absolute trajectory error of an estimated trajectory against the ground truth.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Ate {
    /// Root mean square of the aligned position differences (metres).
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub max: f64,
    /// Poses matched by timestamp (and used).
    pub pairs: usize,
    /// The alignment applied to the estimated poses (row-major 4x4, estimated -> ground truth).
    pub alignment: [[f64; 4]; 4],
}

/// The absolute trajectory error (see the module doc): poses matched within `max_dt`
/// seconds ([`DEFAULT_MAX_DT`] is TUM's), at least 3 matches needed.
pub fn ate(estimated: &[StampedPose], ground_truth: &[StampedPose], max_dt: f64) -> Result<Ate> {
    let ts = |t: &[StampedPose]| t.iter().map(|p| p.timestamp).collect::<Vec<f64>>();
    let pairs = associate(&ts(estimated), &ts(ground_truth), max_dt);
    if pairs.len() < 3 {
        return Err(Error::InvalidArgument(format!(
            "only {} estimated poses match a ground-truth pose within {max_dt} s; the trajectory error needs 3 or more (are the timestamps in the same clock?)",
            pairs.len()
        )));
    }
    let src: Vec<[f64; 3]> = pairs.iter().map(|&(i, _)| estimated[i].pose.t).collect();
    let dst: Vec<[f64; 3]> = pairs.iter().map(|&(_, j)| ground_truth[j].pose.t).collect();
    let align = align_rigid(&src, &dst)?;
    let mut err: Vec<f64> = src
        .iter()
        .zip(&dst)
        .map(|(s, d)| {
            let p = align.apply(*s);
            ((p[0] - d[0]).powi(2) + (p[1] - d[1]).powi(2) + (p[2] - d[2]).powi(2)).sqrt()
        })
        .collect();
    let n = err.len() as f64;
    let rmse = (err.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let mean = err.iter().sum::<f64>() / n;
    err.sort_by(f64::total_cmp);
    let k = err.len();
    let median = if k % 2 == 1 { err[k / 2] } else { 0.5 * (err[k / 2 - 1] + err[k / 2]) };
    Ok(Ate { rmse, mean, median, max: err[k - 1], pairs: k, alignment: align.matrix() })
}
