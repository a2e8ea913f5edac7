//! Every drawn room is a valid scene (no two solids overlap), its camera arc stays inside it,
//! clear of every solid, looking at the table, and seeds give different rooms (seed 0 the
//! bundled one).

use drnet_synthetic::{random_room, room_bounds, room_scene};

#[test]
fn drawn_rooms_are_valid_and_their_cameras_free() {
    let mut sizes = Vec::new();
    for seed in 0..40u64 {
        let (scene, path) = random_room(seed, 40f64.to_radians());
        scene.validate().unwrap_or_else(|e| panic!("room {seed}: {e}"));
        let (lo, hi) = room_bounds(&scene).expect("a room");
        sizes.push((hi[0] - lo[0], scene.objects.len()));
        for i in 0..=20 {
            let pose = path.pose(i as f64 / 20.0).unwrap();
            let eye = pose.t;
            for a in 0..3 {
                assert!(eye[a] > lo[a] + 0.2 && eye[a] < hi[a] - 0.2, "room {seed}: camera {eye:?} outside {lo:?}..{hi:?}");
            }
            let d = scene.signed_distance(eye);
            assert!(d > 0.2, "room {seed}: camera {eye:?} {d} m from a surface");
            // the table top is in front of the camera
            let to = drnet_wgpu::fusion::geom::sub(path.orbit.target, eye);
            let fwd = pose.rotate([0.0, 0.0, 1.0]);
            assert!(to[0] * fwd[0] + to[1] * fwd[1] + to[2] * fwd[2] > 0.0, "room {seed}: the table is behind the camera");
        }
    }
    let bundled = room_scene();
    assert_eq!(random_room(0, 1.0).0.objects.len(), bundled.objects.len());
    sizes.sort_by(|a, b| a.0.total_cmp(&b.0));
    sizes.dedup();
    assert!(sizes.len() > 30, "seeds give the same rooms: {sizes:?}");
}
