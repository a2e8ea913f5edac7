//! Metrics against hand-computed values on tiny maps.

use drnet_wgpu::metrics::{evaluate, Accumulator, PixelStats};

const INF: f32 = f32::INFINITY;

fn close(a: f64, b: f64) {
    assert!((a - b).abs() < 1e-9, "{a} vs {b}");
}

/// A 2x3 map (row-major). gt: [1, 10, 100 / inf, 0, 50]; the inf and 0 pixels are invalid.
/// Errors at the four valid pixels: 0.5, 4, 4, 2.
/// D1 (e > 3 and e > 5 % gt): only pixel 1 (4 > 3 and 4 > 0.5); pixel 2 has 4 < 5 % of 100.
fn tiny() -> (Vec<f32>, Vec<f32>) {
    let gt = vec![1.0, 10.0, 100.0, INF, 0.0, 50.0];
    let pred = vec![1.5, 14.0, 104.0, 3.0, 7.0, 48.0];
    (pred, gt)
}

#[test]
fn all_set_hand_computed() {
    let (pred, gt) = tiny();
    let s = evaluate(&pred, &gt, None, None).unwrap();
    assert!(s.noc.is_none());
    let m = s.all.metrics().unwrap();
    assert_eq!(m.pixels, 4);
    close(m.epe, 10.5 / 4.0);
    close(m.rmse, (36.25f64 / 4.0).sqrt());
    close(m.d1, 25.0);
    close(m.bad1, 75.0); // 4, 4, 2 > 1
    close(m.bad2, 50.0); // 2 is not > 2
    close(m.bad3, 50.0);
    close(m.bad4, 0.0); // 4 is not > 4
}

#[test]
fn noc_set_and_validity_mask() {
    let (pred, gt) = tiny();
    let noc = [true, false, true, true, true, false];
    let s = evaluate(&pred, &gt, None, Some(&noc)).unwrap();
    assert_eq!(s.all.pixels, 4, "the noc mask does not change All");
    let n = s.noc.unwrap().metrics().unwrap();
    // pixels 0 and 2 (3 and 4 have invalid gt): errors 0.5 and 4
    assert_eq!(n.pixels, 2);
    close(n.epe, 2.25);
    close(n.d1, 0.0);
    close(n.bad1, 50.0);
    close(n.bad3, 50.0);
    close(n.bad4, 0.0);
    close(n.rmse, 8.125f64.sqrt());

    // a validity mask removes pixel 1 from both sets
    let valid = [true, false, true, true, true, true];
    let s = evaluate(&pred, &gt, Some(&valid), Some(&noc)).unwrap();
    let a = s.all.metrics().unwrap();
    assert_eq!(a.pixels, 3);
    close(a.epe, 6.5 / 3.0);
    close(a.d1, 0.0);
    assert_eq!(s.noc.unwrap().pixels, 2);
}

#[test]
fn d1_needs_both_thresholds_and_nan_prediction_counts_as_zero() {
    let mut s = PixelStats::default();
    s.add(13.5, 10.0); // e = 3.5 > 3 and > 0.5: D1
    s.add(203.5, 200.0); // e = 3.5 > 3 but < 10: not D1
    s.add(12.9, 10.0); // e = 2.9: not D1
    assert_eq!(s.d1_count, 1);
    let mut t = PixelStats::default();
    t.add(f32::NAN, 2.0);
    t.add(INF, 2.0);
    close(t.metrics().unwrap().epe, 2.0);
}

#[test]
fn empty_sets_and_length_errors() {
    let s = evaluate(&[1.0, 2.0], &[INF, 0.0], None, Some(&[true, true])).unwrap();
    assert!(s.all.metrics().is_none());
    assert!(s.noc.unwrap().metrics().is_none());
    assert!(evaluate(&[1.0], &[1.0, 2.0], None, None).is_err());
    assert!(evaluate(&[1.0, 2.0], &[1.0, 2.0], Some(&[true]), None).is_err());
    assert!(evaluate(&[1.0, 2.0], &[1.0, 2.0], None, Some(&[true])).is_err());
}

fn two_pairs() -> Accumulator {
    let (pred, gt) = tiny();
    let noc = [true, false, true, true, true, false];
    let mut acc = Accumulator::new();
    acc.evaluate("a", &pred, &gt, None, Some(&noc)).unwrap();
    // pair b: errors 0 and 10 (10 > 3 and > 0.1: D1), no noc mask
    let row = acc.evaluate("b,with comma", &[2.0, 12.0], &[2.0, 2.0], None, None).unwrap();
    close(row.all.unwrap().epe, 5.0);
    assert!(row.noc.is_none());
    acc
}

#[test]
fn accumulator_summary_is_pixel_weighted() {
    let acc = two_pairs();
    assert_eq!(acc.rows().len(), 2);
    let s = acc.summary();
    assert_eq!((s.pairs, s.noc_pairs, s.weighting), (2, 1, "pixel"));
    let all = s.all.unwrap();
    assert_eq!(all.pixels, 6);
    close(all.epe, 20.5 / 6.0);
    close(all.d1, 100.0 * 2.0 / 6.0);
    close(all.rmse, ((36.25f64 + 100.0) / 6.0).sqrt());
    // unweighted mean of the per-pair values, for comparison
    let pm = s.all_pair_mean.unwrap();
    close(pm.epe, (2.625 + 5.0) / 2.0);
    close(pm.d1, (25.0 + 50.0) / 2.0);
    // Noc pools only the pair that has a mask
    let noc = s.noc.unwrap();
    assert_eq!(noc.pixels, 2);
    close(noc.epe, 2.25);
}

#[test]
fn json_and_csv_output() {
    let acc = two_pairs();
    let v: serde_json::Value = serde_json::from_str(&acc.to_json()).unwrap();
    assert_eq!(v["pairs"][0]["name"], "a");
    assert_eq!(v["pairs"][0]["all"]["pixels"], 4);
    assert_eq!(v["pairs"][0]["all"]["d1"], 25.0);
    assert!(v["pairs"][1]["noc"].is_null());
    assert_eq!(v["summary"]["weighting"], "pixel");
    assert_eq!(v["summary"]["all"]["pixels"], 6);

    let csv = acc.to_csv();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "name,set,pixels,epe,d1,bad1,bad2,bad3,bad4,rmse");
    assert_eq!(lines.len(), 6, "{csv}");
    assert!(lines[1].starts_with("a,all,4,2.625000,25.000000,75.000000,50.000000,50.000000,0.000000,"));
    assert!(lines[2].starts_with("a,noc,2,2.250000,"));
    assert!(lines[3].starts_with("\"b,with comma\",all,2,5.000000,50.000000,"));
    assert!(lines[4].starts_with("SUMMARY,all,6,"));
    assert!(lines[5].starts_with("SUMMARY,noc,2,"));
}

/// The left-right check, hand-computed: one row of 5 px. Left pixel x matches x - dL in the
/// right view, whose disparity is read linearly there.
#[test]
fn lr_discrepancy_hand_computed() {
    use drnet_wgpu::metrics::lr_discrepancy;
    let left = [0.0, 1.0, 1.5, 4.0, 9.0];
    let right = [1.0, 2.0, 3.0, 4.0, 5.0];
    let got = lr_discrepancy(&left, &right, 5);
    // x = 0: dR(0) = 1 -> 1; x = 1: dR(0) = 1 -> 0; x = 2: dR(0.5) = 1.5 -> 0;
    // x = 3: dR(-1) falls outside -> inf; x = 4: dR(-5) outside -> inf
    assert_eq!(got[..3], [1.0, 0.0, 0.0]);
    assert!(got[3].is_infinite() && got[4].is_infinite());
    // a non-finite disparity is inconsistent too
    assert!(lr_discrepancy(&[f32::NAN], &[0.0], 1)[0].is_infinite());
}
