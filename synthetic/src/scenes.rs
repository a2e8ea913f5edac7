//! The bundled scenes and their paths: the table top ([`table_scene`], [`table_orbit`]) the
//! RGB-D benchmark uses, and the furnished room ([`room_scene`], [`room_path`]) of the stereo
//! video; the default intrinsics.

use drnet_wgpu::fusion::camera::Intrinsics;
use drnet_wgpu::fusion::geom::{add, V3};

use crate::paths::{Handheld, Orbit};
use crate::scene::{Object, Pattern, Scene, Solid, Texture};


fn tex(a: [f64; 3], b: [f64; 3], period: f64, pattern: Pattern) -> Texture {
    Texture { a, b, period, pattern }
}

/// Where [`table_scene`] and [`table_orbit`] put the centre of the table top: off the voxel
/// lattice of every usual voxel size (1, 2, 4, 5, 10 mm), so no face of the scene lies on a
/// lattice plane (a face on a lattice plane is a special case for marching cubes, not what
/// real data gives a benchmark).
pub const TABLE_ORIGIN: V3 = [0.00061, -0.00043, 0.00037];

/// The default scene: a table top (1.0 x 0.8 x 0.04 m, its top at height
/// `TABLE_ORIGIN[2]`) with a box, a cube, an upright cylinder and a sphere standing on it
/// and a small ball on the box. Positions below are relative to [`TABLE_ORIGIN`].
pub fn table_scene() -> Scene {
    let obj = |name: &str, solid, texture| Object { name: name.to_string(), solid, texture };
    Scene {
        objects: vec![
            obj(
                "table",
                Solid::Box { center: [0.0, 0.0, -0.02], yaw: 0.0, half: [0.5, 0.4, 0.02] },
                tex([0.55, 0.36, 0.2], [0.85, 0.7, 0.5], 0.05, Pattern::Checker2),
            ),
            obj(
                "box",
                Solid::Box { center: [-0.15, 0.08, 0.06], yaw: 0.35, half: [0.12, 0.07, 0.06] },
                tex([0.15, 0.3, 0.75], [0.9, 0.9, 0.95], 0.03, Pattern::Stripes),
            ),
            obj(
                "cube",
                Solid::Box { center: [0.17, -0.12, 0.045], yaw: -0.6, half: [0.045; 3] },
                tex([0.8, 0.15, 0.1], [0.95, 0.85, 0.2], 0.02, Pattern::Checker3),
            ),
            obj(
                "cylinder",
                Solid::Cylinder { center: [-0.1, -0.17, 0.1], radius: 0.05, half_height: 0.1 },
                tex([0.1, 0.55, 0.25], [0.85, 0.95, 0.8], 0.025, Pattern::Stripes),
            ),
            obj(
                "sphere",
                Solid::Sphere { center: [0.16, 0.14, 0.07], radius: 0.07 },
                tex([0.45, 0.1, 0.6], [0.95, 0.8, 0.95], 0.03, Pattern::Checker3),
            ),
            obj(
                "ball",
                Solid::Sphere { center: [-0.15, 0.08, 0.155], radius: 0.035 },
                tex([0.9, 0.5, 0.05], [0.2, 0.2, 0.2], 0.02, Pattern::Checker3),
            ),
        ],
        support: Some(0),
    }
    .translated(TABLE_ORIGIN)
}

/// The default path for [`table_scene`]: once around the table, 0.7-1.0 m out and 0.3-0.6 m
/// above the objects, so they are 0.6-1.5 m from the camera.
pub fn table_orbit() -> Orbit {
    Orbit {
        target: add(TABLE_ORIGIN, [0.0, 0.0, 0.06]),
        radius: 0.85,
        radius_wobble: 0.15,
        height: 0.45,
        height_wobble: 0.15,
        start: -std::f64::consts::FRAC_PI_2,
        sweep: 2.0 * std::f64::consts::PI,
        look_wobble: 0.03,
    }
}

/// TUM-like intrinsics for an image of the given size (fx = fy = 525 at 640 px wide, the
/// principal point at the centre).
pub fn default_intrinsics(width: u32, height: u32) -> Intrinsics {
    let f = 525.0 * width as f64 / 640.0;
    Intrinsics { fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0, width, height }
}

/// Where [`room_scene`] puts its floor's centre: off the voxel lattice of the usual voxel sizes
/// (see [`TABLE_ORIGIN`]).
pub const ROOM_ORIGIN: V3 = [0.00071, -0.00053, 0.00029];

/// A furnished room (4.6 x 4.0 x 2.6 m, floor at height `ROOM_ORIGIN[2]`) for stereo video:
/// nearly textureless walls (a faint paint texture), a striped rug (a repeated pattern), a
/// table on four thin legs with a ball, a vase and a cube on it, a textureless cabinet, a
/// shelf with a fine checker (repeated), a ball and a bin on the floor, and a floor lamp
/// (a thin pole on a base under a round shade). Positions below are relative to
/// [`ROOM_ORIGIN`]; the table top's centre is [`ROOM_TABLE`].
pub fn room_scene() -> Scene {
    let obj = |name: &str, solid, texture| Object { name: name.to_string(), solid, texture };
    let mut objects = vec![
        obj(
            "room",
            Solid::Room { center: [0.0, 0.0, 1.3], yaw: 0.0, half: [2.3, 2.0, 1.3] },
            tex([0.78, 0.76, 0.72], [0.86, 0.84, 0.8], 0.35, Pattern::Noise),
        ),
        obj("rug", Solid::Box { center: [0.9, -0.65, 0.005], yaw: 0.2, half: [0.8, 0.5, 0.005] }, tex([0.55, 0.12, 0.1], [0.9, 0.8, 0.6], 0.06, Pattern::Stripes)),
        obj("table", Solid::Box { center: [ROOM_TABLE[0], ROOM_TABLE[1], 0.74], yaw: 0.1, half: [0.6, 0.35, 0.02] }, tex([0.45, 0.28, 0.14], [0.7, 0.5, 0.3], 0.15, Pattern::Noise)),
        obj("table ball", Solid::Sphere { center: [-0.55, 0.35, 0.84], radius: 0.08 }, tex([0.1, 0.35, 0.7], [0.9, 0.9, 0.95], 0.04, Pattern::Checker3)),
        obj("vase", Solid::Cylinder { center: [0.05, 0.2, 0.88], radius: 0.05, half_height: 0.12 }, tex([0.1, 0.5, 0.3], [0.85, 0.9, 0.75], 0.03, Pattern::Stripes)),
        obj("cube", Solid::Box { center: [0.2, 0.47, 0.82], yaw: 0.5, half: [0.06; 3] }, tex([0.8, 0.15, 0.1], [0.95, 0.85, 0.2], 0.02, Pattern::Checker3)),
        obj("cabinet", Solid::Box { center: [-1.6, -1.3, 0.45], yaw: 0.0, half: [0.5, 0.25, 0.45] }, tex([0.62, 0.64, 0.66], [0.62, 0.64, 0.66], 1.0, Pattern::Plain)),
        obj("shelf", Solid::Box { center: [1.3, 1.6, 0.8], yaw: 0.0, half: [0.6, 0.18, 0.8] }, tex([0.2, 0.15, 0.1], [0.85, 0.75, 0.55], 0.08, Pattern::Checker3)),
        obj("ball", Solid::Sphere { center: [0.6, 1.0, 0.18], radius: 0.18 }, tex([0.9, 0.5, 0.05], [0.2, 0.2, 0.2], 0.07, Pattern::Checker3)),
        obj("bin", Solid::Cylinder { center: [-1.5, 1.0, 0.2], radius: 0.14, half_height: 0.2 }, tex([0.3, 0.3, 0.35], [0.6, 0.65, 0.7], 0.1, Pattern::Noise)),
        obj("lamp base", Solid::Cylinder { center: [1.9, 0.3, 0.015], radius: 0.16, half_height: 0.015 }, tex([0.15, 0.15, 0.15], [0.3, 0.3, 0.3], 0.05, Pattern::Noise)),
        obj("lamp pole", Solid::Cylinder { center: [1.9, 0.3, 0.73], radius: 0.012, half_height: 0.7 }, tex([0.7, 0.7, 0.72], [0.4, 0.4, 0.42], 0.05, Pattern::Stripes)),
        obj("lamp shade", Solid::Sphere { center: [1.9, 0.3, 1.55], radius: 0.12 }, tex([0.95, 0.9, 0.75], [0.8, 0.7, 0.5], 0.05, Pattern::Noise)),
    ];
    // the table's legs: thin cylinders from the floor to the top's underside, 6 cm in from its corners
    let (c, s) = (0.1f64.cos(), 0.1f64.sin());
    for (n, (sx, sy)) in [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)].into_iter().enumerate() {
        let (lx, ly) = (sx * 0.54, sy * 0.29);
        let center = [ROOM_TABLE[0] + c * lx - s * ly, ROOM_TABLE[1] + s * lx + c * ly, 0.36];
        objects.push(obj(&format!("table leg {}", n + 1), Solid::Cylinder { center, radius: 0.022, half_height: 0.36 }, tex([0.25, 0.2, 0.15], [0.4, 0.3, 0.2], 0.05, Pattern::Noise)));
    }
    Scene { objects, support: Some(0) }.translated(ROOM_ORIGIN)
}

/// The centre of [`room_scene`]'s table top (x, y relative to [`ROOM_ORIGIN`]; the top is at
/// height 0.76).
pub const ROOM_TABLE: [f64; 2] = [-0.2, 0.3];

/// The default path through [`room_scene`]: a `sweep` (radians) of an arc 1.5 m around the
/// table at 1.45-1.6 m height (a standing person's camera), looking at the table, with a 1 cm
/// shake. The table is then 1.1-2 m away and the walls 2-4 m.
pub fn room_path(sweep: f64) -> Handheld {
    let target = add(ROOM_ORIGIN, [ROOM_TABLE[0], ROOM_TABLE[1], 0.76]);
    Handheld {
        orbit: Orbit {
            target,
            radius: 1.5,
            radius_wobble: 0.08,
            height: 0.75,
            height_wobble: 0.05,
            start: -1.75 - sweep / 2.0 + 0.35,
            sweep,
            look_wobble: 0.05,
        },
        shake: 0.01,
        look_shake: 0.02,
    }
}
