//! Camera paths: [`look_at`], a smooth [`Orbit`] around a target and a [`Handheld`] camera
//! (an orbit with a hand's shake).

use drnet_wgpu::error::{Error, Result};
use drnet_wgpu::fusion::camera::Pose;
use drnet_wgpu::fusion::geom::{add, cross, norm, normalize, scale, sub, V3};
use drnet_wgpu::fusion::trajectory::StampedPose;
use serde::Serialize;


// ---------------------------------------------------------------------------- camera path

/// A camera-to-world pose at `eye` looking at `target`, world `up` pointing up in the image
/// (camera x right, y down, z forward).
pub fn look_at(eye: V3, target: V3, up: V3) -> Result<Pose> {
    let z = normalize(sub(target, eye));
    let x = normalize(cross(z, up));
    if z == [0.0; 3] || x == [0.0; 3] || !eye.iter().chain(&target).all(|v| v.is_finite()) {
        return Err(Error::InvalidArgument(format!("look_at: eye {eye:?}, target {target:?} and up {up:?} give no view direction")));
    }
    let y = cross(z, x);
    Ok(Pose { r: [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]], t: eye })
}

/// A smooth path around a target: at parameter `s` in [0, 1] the camera is at angle
/// `start + sweep s` about the vertical through `target`, at horizontal distance
/// `radius + radius_wobble sin(4 pi s)` and height `height + height_wobble sin(2 pi s + 0.5)`
/// above the target, looking at the target moved by `look_wobble` (sin, cos of 6 pi s in
/// x and y).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Orbit {
    pub target: V3,
    pub radius: f64,
    pub radius_wobble: f64,
    pub height: f64,
    pub height_wobble: f64,
    pub start: f64,
    pub sweep: f64,
    pub look_wobble: f64,
}

impl Orbit {
    pub fn pose(&self, s: f64) -> Result<Pose> {
        let tau = 2.0 * std::f64::consts::PI;
        let a = self.start + self.sweep * s;
        let r = self.radius + self.radius_wobble * (2.0 * tau * s).sin();
        let h = self.height + self.height_wobble * (tau * s + 0.5).sin();
        let eye = add(self.target, [r * a.cos(), r * a.sin(), h]);
        let look = add(self.target, [self.look_wobble * (3.0 * tau * s).sin(), self.look_wobble * (3.0 * tau * s).cos(), 0.0]);
        look_at(eye, look, [0.0, 0.0, 1.0])
    }

    /// `frames` poses evenly along the path, timestamped at `fps` from `t0` seconds
    /// (rounded to microseconds, so they print and read back exactly).
    pub fn poses(&self, frames: usize, fps: f64, t0: f64) -> Result<Vec<StampedPose>> {
        (0..frames)
            .map(|i| {
                let s = if frames > 1 { i as f64 / (frames - 1) as f64 } else { 0.0 };
                let timestamp = ((t0 + i as f64 / fps) * 1e6).round() / 1e6;
                Ok(StampedPose { timestamp, pose: self.pose(s)? })
            })
            .collect()
    }
}

/// A handheld camera: a smooth [`Orbit`] plus a small, smooth shake (three incommensurate waves
/// per axis) of the camera position (`shake` metres) and of the point it looks at
/// (`look_shake` metres), as a hand holding a camera moves it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Handheld {
    pub orbit: Orbit,
    pub shake: f64,
    pub look_shake: f64,
}

impl Handheld {
    /// The same arc without the orbit's wobbles and the shake: a steady camera, for short
    /// sequences (the wobbles run their cycles over the whole path, so over a few frames they
    /// would jump).
    pub fn steady(self) -> Handheld {
        Handheld { orbit: Orbit { radius_wobble: 0.0, height_wobble: 0.0, look_wobble: 0.0, ..self.orbit }, shake: 0.0, look_shake: 0.0 }
    }

    pub fn pose(&self, s: f64) -> Result<Pose> {
        let base = self.orbit.pose(s)?;
        let tau = 2.0 * std::f64::consts::PI;
        let wave = |ph: f64| ((tau * 2.3 * s + ph).sin() + 0.6 * (tau * 5.1 * s + 2.0 * ph).sin() + 0.3 * (tau * 9.7 * s + 3.0 * ph).sin()) / 1.9;
        let eye = add(base.t, [self.shake * wave(0.3), self.shake * wave(1.9), self.shake * wave(4.1)]);
        let fwd = base.rotate([0.0, 0.0, 1.0]);
        let dist = norm(sub(self.orbit.target, base.t));
        let target = add(add(base.t, scale(fwd, dist)), [self.look_shake * wave(2.7), self.look_shake * wave(5.3), self.look_shake * wave(0.9)]);
        look_at(eye, target, [0.0, 0.0, 1.0])
    }

    /// `frames` poses evenly along the path, timestamped at `fps` from `t0` (microseconds).
    pub fn poses(&self, frames: usize, fps: f64, t0: f64) -> Result<Vec<StampedPose>> {
        (0..frames)
            .map(|i| {
                let s = if frames > 1 { i as f64 / (frames - 1) as f64 } else { 0.0 };
                Ok(StampedPose { timestamp: ((t0 + i as f64 / fps) * 1e6).round() / 1e6, pose: self.pose(s)? })
            })
            .collect()
    }
}
