//! Synthetic RGB-D and stereo sequences with exact ground truth, for drnet-wgpu's tests,
//! examples and benches (the library does not ship them): analytic textured solids, exact
//! rendering, the ground-truth mesh and exact closest points, camera paths, and the writers of
//! the folders `drnet-wgpu fuse` and `drnet-wgpu reconstruct` read.
//!
//! By stage:
//! * [`scene`](Scene): a [`Scene`] is a list of [`Object`]s, each a [`Solid`] (a box turned
//!   about the vertical, a sphere, an upright capped cylinder, a room's walls) with a
//!   [`Texture`] defined in world coordinates (so colour does not depend on the view). World z
//!   is up, metres. One box may be the *support* (a table top): objects whose bottom lies on
//!   its top face (within 1 nm) rest on it. The surface of the scene is the boundary of the
//!   union of the solids, less what no camera above the support's top can see: the faces an
//!   object rests on (its bottom and the footprint it covers on the support are cut away) and
//!   the support's underside. Objects must not overlap each other (resting is touching, not
//!   overlapping). [`Scene::closest_point`] and [`Scene::signed_distance`] are exact on that
//!   surface (negative inside a solid), from its analytic patches.
//! * ground truth ([`Scene::ground_truth_mesh`]): the same surface tessellated, planar faces
//!   exactly (up to f32 rounding), spheres (subdivided icosahedra) and cylinders (prisms)
//!   finely, with a bound on the distance between the mesh and the true surface (the largest
//!   gap between a triangle and its sphere or cylinder, plus f32 rounding of the stored
//!   vertices).
//! * rendering ([`Scene::render`]): one ray per pixel through the pixel centre (integer
//!   coordinates, as in [`drnet_wgpu::fusion::Intrinsics`]), exact ray-solid intersection in
//!   f64; depth is the camera-frame z of the nearest hit (0 where the ray hits nothing), colour
//!   the texture there, normal the exact surface normal in the camera frame.
//!   [`Scene::render_stereo`] renders shaded, noisy, supersampled stereo pairs with exact
//!   disparity and occlusion.
//! * camera paths: [`look_at`], [`Orbit`] (smooth, around a target), [`Handheld`] (an orbit and
//!   a hand's shake).
//! * the bundled scenes: [`table_scene`] with [`table_orbit`] (a few objects on a table top
//!   seen from 0.6-1.5 m, the RGB-D benchmark's), [`room_scene`] with [`room_path`] (a
//!   furnished room, the stereo video's), [`default_intrinsics`]; [`random_room`]: rooms drawn
//!   from a seed (seed 0 the bundled one) with their camera arcs, for experiments on rooms a
//!   method was not tuned on.
//! * writers: [`write_sequence`] renders a path and writes a TUM RGB-D folder (`rgb/`, `depth/`
//!   16-bit PNGs at the depth scale, `rgb.txt`, `depth.txt`, `groundtruth.txt`, `camera.txt`);
//!   [`write_stereo_sequence`] a stereo video folder (`left/`, `right/`, `camera.txt`,
//!   `poses.txt`, and exact depth, disparity, occlusion and normals under `gt/`); both with the
//!   ground-truth mesh (`gt_mesh.ply`) and `synthetic.json` (what was written, the mesh's error
//!   bound).
//!
//! `cargo run --release --example synth_rgbd -- DIR` and `--example synth_stereo -- DIR` write
//! the two kinds of folder.

mod paths;
mod render;
mod rooms;
mod scene;
mod scenes;
mod tessellate;
mod write;

pub use paths::{look_at, Handheld, Orbit};
pub use rooms::{random_room, room_bounds};
pub use render::{right_pose, StereoFrame, StereoRender, View, AMBIENT, LIGHT_DIR};
pub use scene::{Object, Pattern, Scene, Solid, SurfacePoint, Texture};
pub use scenes::{default_intrinsics, room_path, room_scene, table_orbit, table_scene, ROOM_ORIGIN, ROOM_TABLE, TABLE_ORIGIN};
pub use tessellate::GroundTruth;
pub use write::{write_sequence, write_stereo_sequence, SequenceInfo, StereoSequenceInfo};
