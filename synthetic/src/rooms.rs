//! Furnished rooms drawn from a seed, with the handheld arc that films each: for experiments
//! and thresholds on rooms a method was not tuned on. Seed 0 is the bundled room
//! ([`crate::room_scene`] along [`crate::room_path`]); every other seed draws the room's size
//! and wall paint, a table (on four legs, in the middle third of the room) with one to four
//! objects on it, two to five pieces of furniture against the walls, up to three objects on
//! the floor, maybe a rug and a floor lamp, each with a texture drawn from the ones stereo
//! meets in rooms: smooth paint and wood (`Noise`), none at all (`Plain`), and repeated
//! patterns (`Stripes`, `Checker3`); and the camera's arc around the table (radius, height,
//! where it starts). Nothing is lit differently: the renderer has one light.

use drnet_wgpu::fusion::geom::{add, SplitMix64, V3};

use crate::paths::{Handheld, Orbit};
use crate::scene::{Object, Pattern, Scene, Solid, Texture};
use crate::scenes::{room_path, room_scene, ROOM_ORIGIN};

/// Uniform in [lo, hi).
fn uniform(r: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * r.next_f64()
}

/// An integer in lo..=hi.
fn count(r: &mut SplitMix64, lo: u64, hi: u64) -> u64 {
    lo + r.next_u64() % (hi - lo + 1)
}

/// A colour around `base` (each channel moved by up to `spread`), kept in [0.02, 0.98].
fn colour(r: &mut SplitMix64, base: [f64; 3], spread: f64) -> [f64; 3] {
    base.map(|c| (c + uniform(r, -spread, spread)).clamp(0.02, 0.98))
}

/// A texture of a surface in a room: paint or wood (smooth noise), plain, stripes or a fine
/// checker, by the weights given (noise, plain, stripes, checker).
fn texture(r: &mut SplitMix64, weights: [f64; 4]) -> Texture {
    let total: f64 = weights.iter().sum();
    let mut pick = uniform(r, 0.0, total);
    let mut kind = 0;
    for (i, w) in weights.iter().enumerate() {
        if pick < *w {
            kind = i;
            break;
        }
        pick -= w;
    }
    let a = colour(r, [0.5, 0.45, 0.4], 0.4);
    match kind {
        0 => Texture { a, b: colour(r, a, 0.25), period: uniform(r, 0.08, 0.4), pattern: Pattern::Noise },
        1 => Texture { a, b: a, period: 1.0, pattern: Pattern::Plain },
        2 => Texture { a, b: colour(r, [0.5; 3], 0.45), period: uniform(r, 0.03, 0.1), pattern: Pattern::Stripes },
        _ => Texture { a, b: colour(r, [0.5; 3], 0.45), period: uniform(r, 0.02, 0.08), pattern: Pattern::Checker3 },
    }
}

/// Room `seed` and the arc filming it (`sweep` radians of it); seed 0 is the bundled room.
pub fn random_room(seed: u64, sweep: f64) -> (Scene, Handheld) {
    if seed == 0 {
        return (room_scene(), room_path(sweep));
    }
    let mut r = SplitMix64(seed.wrapping_mul(0x2545_f491_4f6c_dd1d) ^ 0x6a09_e667_f3bc_c909);
    let obj = |name: String, solid, texture| Object { name, solid, texture };
    // the room: half sizes, and faint paint (or plain, or a wallpaper's stripes) on its walls
    let half = [uniform(&mut r, 1.9, 3.0), uniform(&mut r, 1.7, 2.6), uniform(&mut r, 1.2, 1.5)];
    let wall = {
        let mut t = texture(&mut r, [0.55, 0.25, 0.2, 0.0]);
        t.a = colour(&mut r, [0.8, 0.78, 0.74], 0.12);
        if t.pattern == Pattern::Noise {
            t.b = colour(&mut r, t.a, 0.06);
            t.period = uniform(&mut r, 0.25, 0.5);
        } else if t.pattern == Pattern::Plain {
            t.b = t.a;
        }
        t
    };
    let mut objects = vec![obj("room".into(), Solid::Room { center: [0.0, 0.0, half[2]], yaw: 0.0, half }, wall)];
    // the table, in the middle third, and the camera's circle around it, clear of the walls by 0.45 m
    let table = [uniform(&mut r, -half[0] / 6.0, half[0] / 6.0), uniform(&mut r, -half[1] / 6.0, half[1] / 6.0)];
    let room_reach = (half[0] - table[0].abs()).min(half[1] - table[1].abs()) - 0.45;
    let radius = uniform(&mut r, 1.3, 1.8).min(room_reach);
    let (tyaw, thalf, theight) = (uniform(&mut r, -0.5, 0.5), [uniform(&mut r, 0.45, 0.7), uniform(&mut r, 0.3, 0.45), 0.02], uniform(&mut r, 0.7, 0.78));
    let wood = Texture { pattern: Pattern::Noise, a: colour(&mut r, [0.45, 0.3, 0.16], 0.12), b: colour(&mut r, [0.7, 0.5, 0.3], 0.12), period: uniform(&mut r, 0.1, 0.25) };
    objects.push(obj("table".into(), Solid::Box { center: [table[0], table[1], theight - 0.02], yaw: tyaw, half: thalf }, wood));
    let (c, s) = (tyaw.cos(), tyaw.sin());
    let on_table = |lx: f64, ly: f64| [table[0] + c * lx - s * ly, table[1] + s * lx + c * ly];
    // the table's footprint as an axis-aligned box (its half extents)
    let tfoot = [c.abs() * thalf[0] + s.abs() * thalf[1], s.abs() * thalf[0] + c.abs() * thalf[1]];
    // what stands on the floor: (centre, half extents), kept apart
    let mut footprints: Vec<([f64; 2], [f64; 2])> = vec![(table, tfoot)];
    // a rug under the table, maybe: the legs stand on it
    let rug_top = if r.next_f64() < 0.5 {
        let t = texture(&mut r, [0.3, 0.0, 0.4, 0.3]);
        let h = [tfoot[0] + uniform(&mut r, 0.15, 0.4), tfoot[1] + uniform(&mut r, 0.15, 0.4), 0.005];
        objects.push(obj("rug".into(), Solid::Box { center: [table[0], table[1], 0.005], yaw: 0.0, half: h }, t));
        footprints[0] = (table, [h[0], h[1]]);
        0.01
    } else {
        0.0
    };
    for (n, (sx, sy)) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)].into_iter().enumerate() {
        let p = on_table(sx * (thalf[0] - 0.06), sy * (thalf[1] - 0.06));
        let leg = Texture { pattern: Pattern::Noise, a: [0.25, 0.2, 0.15], b: [0.4, 0.3, 0.2], period: 0.05 };
        let hh = (theight - 0.04 - rug_top) / 2.0;
        objects.push(obj(format!("table leg {}", n + 1), Solid::Cylinder { center: [p[0], p[1], rug_top + hh], radius: 0.022, half_height: hh }, leg));
    }
    // things on the table, apart from each other
    let top = theight;
    let mut placed: Vec<([f64; 2], f64)> = Vec::new();
    for n in 0..count(&mut r, 1, 4) {
        let size = uniform(&mut r, 0.045, 0.09);
        for _ in 0..20 {
            let p = on_table(uniform(&mut r, -thalf[0] + size + 0.03, thalf[0] - size - 0.03), uniform(&mut r, -thalf[1] + size + 0.03, thalf[1] - size - 0.03));
            if placed.iter().any(|(q, e)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() < size + e + 0.02) {
                continue;
            }
            let t = texture(&mut r, [0.3, 0.1, 0.3, 0.3]);
            let solid = match r.next_u64() % 3 {
                0 => Solid::Sphere { center: [p[0], p[1], top + size], radius: size },
                1 => {
                    let hh = uniform(&mut r, 0.06, 0.14);
                    Solid::Cylinder { center: [p[0], p[1], top + hh], radius: 0.7 * size, half_height: hh }
                }
                _ => Solid::Box { center: [p[0], p[1], top + size], yaw: uniform(&mut r, 0.0, 1.5), half: [size; 3] },
            };
            objects.push(obj(format!("table object {}", n + 1), solid, t));
            placed.push((p, size));
            break;
        }
    }
    // furniture against the walls, outside the camera's circle and apart from the rest
    for n in 0..count(&mut r, 2, 5) {
        for _ in 0..30 {
            let wall = r.next_u64() % 4;
            let (along, depth, height) = (uniform(&mut r, 0.3, 0.7), uniform(&mut r, 0.15, 0.3), uniform(&mut r, 0.3, 1.0));
            // (half extents in x, y) and the centre against wall 0: +x, 1: -x, 2: +y, 3: -y
            let (hx, hy) = if wall < 2 { (depth, along) } else { (along, depth) };
            let center = match wall {
                0 => [half[0] - hx - 0.01, uniform(&mut r, -half[1] + hy, half[1] - hy)],
                1 => [-half[0] + hx + 0.01, uniform(&mut r, -half[1] + hy, half[1] - hy)],
                2 => [uniform(&mut r, -half[0] + hx, half[0] - hx), half[1] - hy - 0.01],
                _ => [uniform(&mut r, -half[0] + hx, half[0] - hx), -half[1] + hy + 0.01],
            };
            // nearest point of the box to the table: clear of the camera's circle by 0.4 m
            let nx = (table[0] - center[0]).clamp(-hx, hx) + center[0];
            let ny = (table[1] - center[1]).clamp(-hy, hy) + center[1];
            let clear = ((nx - table[0]).powi(2) + (ny - table[1]).powi(2)).sqrt() > radius + 0.4;
            let overlaps = footprints.iter().any(|(q, e)| (center[0] - q[0]).abs() < hx + e[0] + 0.05 && (center[1] - q[1]).abs() < hy + e[1] + 0.05);
            if !clear || overlaps {
                continue;
            }
            let t = texture(&mut r, [0.3, 0.3, 0.15, 0.25]);
            objects.push(obj(format!("furniture {}", n + 1), Solid::Box { center: [center[0], center[1], height], yaw: 0.0, half: [hx, hy, height] }, t));
            footprints.push((center, [hx, hy]));
            break;
        }
    }
    // things on the floor between the table and the walls, and a lamp, away from the furniture
    let free = |p: [f64; 2], e: f64, footprints: &[([f64; 2], [f64; 2])]| {
        p[0].abs() < half[0] - e - 0.05
            && p[1].abs() < half[1] - e - 0.05
            && footprints.iter().all(|(q, h)| (p[0] - q[0]).abs() > h[0] + e + 0.05 || (p[1] - q[1]).abs() > h[1] + e + 0.05)
    };
    let floor_objects = count(&mut r, 0, 3);
    for n in 0..floor_objects {
        let size = uniform(&mut r, 0.1, 0.22);
        let a = uniform(&mut r, 0.0, std::f64::consts::TAU);
        let d = uniform(&mut r, 0.95, radius + 0.8);
        let p = [table[0] + d * a.cos(), table[1] + d * a.sin()];
        if !free(p, size, &footprints) {
            continue;
        }
        let t = texture(&mut r, [0.4, 0.1, 0.2, 0.3]);
        let solid = if r.next_u64() % 2 == 0 {
            Solid::Sphere { center: [p[0], p[1], size], radius: size }
        } else {
            Solid::Cylinder { center: [p[0], p[1], size], radius: 0.8 * size, half_height: size }
        };
        objects.push(obj(format!("floor object {}", n + 1), solid, t));
        footprints.push((p, [size, size]));
    }
    if r.next_f64() < 0.4 {
        let a = uniform(&mut r, 0.0, std::f64::consts::TAU);
        let d = radius + uniform(&mut r, 0.3, 0.7);
        let p = [table[0] + d * a.cos(), table[1] + d * a.sin()];
        if free(p, 0.16, &footprints) {
            let grey = Texture { pattern: Pattern::Noise, a: [0.15, 0.15, 0.15], b: [0.3, 0.3, 0.3], period: 0.05 };
            let shade = Texture { pattern: Pattern::Noise, a: colour(&mut r, [0.92, 0.88, 0.75], 0.06), b: colour(&mut r, [0.8, 0.7, 0.5], 0.08), period: 0.05 };
            objects.push(obj("lamp base".into(), Solid::Cylinder { center: [p[0], p[1], 0.015], radius: 0.16, half_height: 0.015 }, grey));
            objects.push(obj("lamp pole".into(), Solid::Cylinder { center: [p[0], p[1], 0.73], radius: 0.012, half_height: 0.7 }, Texture { pattern: Pattern::Stripes, a: [0.7, 0.7, 0.72], b: [0.4, 0.4, 0.42], period: 0.05 }));
            objects.push(obj("lamp shade".into(), Solid::Sphere { center: [p[0], p[1], 1.55], radius: 0.12 }, shade));
        }
    }
    let scene = Scene { objects, support: Some(0) }.translated(ROOM_ORIGIN);
    // the camera: an arc of the circle at a standing person's height, looking at the table top
    let target = add(ROOM_ORIGIN, [table[0], table[1], top]);
    let path = Handheld {
        orbit: Orbit {
            target,
            radius,
            radius_wobble: 0.08,
            height: uniform(&mut r, 0.65, 0.85),
            height_wobble: 0.05,
            start: uniform(&mut r, 0.0, std::f64::consts::TAU),
            sweep,
            look_wobble: 0.05,
        },
        shake: 0.01,
        look_shake: 0.02,
    };
    (scene, path)
}

/// The corner of room `seed`'s floor (x, y) and its top (z), for checks: the camera must stay
/// inside.
pub fn room_bounds(scene: &Scene) -> Option<(V3, V3)> {
    scene.objects.iter().find_map(|o| match o.solid {
        Solid::Room { center, half, .. } => Some((add(center, half.map(|h| -h)), add(center, half))),
        _ => None,
    })
}
