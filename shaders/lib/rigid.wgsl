// Rigid transforms as the fusion kernels pass them: three rows of a row-major 3x4 matrix
// (camera-to-world or its inverse), evaluated in the CPU reference's order. Pulled in with
// `// #include rigid` (lib/fusion.wgsl includes it).

// m * (q, 1) for a row-major rigid transform (three rows), each row ((m0 x + m1 y) + m2 z) + m3.
fn transform(m: array<vec4<f32>, 3>, q: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        m[0].x * q.x + m[0].y * q.y + m[0].z * q.z + m[0].w,
        m[1].x * q.x + m[1].y * q.y + m[1].z * q.z + m[1].w,
        m[2].x * q.x + m[2].y * q.y + m[2].z * q.z + m[2].w,
    );
}

// The rotation part of m applied to a direction.
fn rotate(m: array<vec4<f32>, 3>, d: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(
        m[0].x * d.x + m[0].y * d.y + m[0].z * d.z,
        m[1].x * d.x + m[1].y * d.y + m[1].z * d.z,
        m[2].x * d.x + m[2].y * d.y + m[2].z * d.z,
    );
}
