//! Built-in shapes, tessellated, in local coordinates (metres; the scene file's transform puts
//! them in the world). Texture coordinates span [0, 1] over each shape.

use glam::{Vec2, Vec3};

use super::Triangle;

fn tri(p: [Vec3; 3], n: [Vec3; 3], uv: [Vec2; 3], material: u32, object: u32) -> Triangle {
    Triangle {
        p,
        n,
        uv,
        material,
        object,
    }
}

/// A quad with corners `o`, `o + u`, `o + u + v`, `o + v`, facing `normal`.
fn quad(o: Vec3, u: Vec3, v: Vec3, normal: Vec3, material: u32, object: u32) -> [Triangle; 2] {
    let (a, b, c, d) = (o, o + u, o + u + v, o + v);
    let n = [normal; 3];
    // Wind so that the geometric normal agrees with `normal`.
    let flip = u.cross(v).dot(normal) < 0.0;
    let (t0, t1) = if flip {
        ([a, c, b], [a, d, c])
    } else {
        ([a, b, c], [a, c, d])
    };
    let uvs = |pts: [Vec3; 3]| {
        pts.map(|p| {
            let q = p - o;
            Vec2::new(q.dot(u) / u.length_squared(), q.dot(v) / v.length_squared())
        })
    };
    [
        tri(t0, n, uvs(t0), material, object),
        tri(t1, n, uvs(t1), material, object),
    ]
}

/// A rectangle of `size = [x extent, z extent]` in the local y = 0 plane, centred at the
/// origin, facing -y (up in the y-down world: a floor).
pub fn plane(size: [f32; 2], material: u32, object: u32) -> Vec<Triangle> {
    let (a, b) = (size[0] / 2.0, size[1] / 2.0);
    quad(
        Vec3::new(-a, 0.0, -b),
        Vec3::new(size[0], 0.0, 0.0),
        Vec3::new(0.0, 0.0, size[1]),
        Vec3::NEG_Y,
        material,
        object,
    )
    .to_vec()
}

/// An axis-aligned box of `size` centred at the origin, normals outward.
pub fn cuboid(size: [f32; 3], material: u32, object: u32) -> Vec<Triangle> {
    let h = Vec3::from_array(size) / 2.0;
    let mut out = Vec::with_capacity(12);
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let mut n = Vec3::ZERO;
            n[axis] = sign;
            let (ua, va) = ((axis + 1) % 3, (axis + 2) % 3);
            let mut u = Vec3::ZERO;
            u[ua] = 2.0 * h[ua];
            let mut v = Vec3::ZERO;
            v[va] = 2.0 * h[va];
            let o = n * h - u / 2.0 - v / 2.0;
            out.extend(quad(o, u, v, n, material, object));
        }
    }
    out
}

/// A UV sphere of `radius` centred at the origin with `segments` around (at least 8) and
/// `segments / 2` from pole to pole, with smooth (radial) normals.
pub fn sphere(radius: f32, segments: u32, material: u32, object: u32) -> Vec<Triangle> {
    let seg = segments.max(8);
    let rings = seg / 2;
    let point = |i: u32, j: u32| {
        let theta = std::f32::consts::TAU * i as f32 / seg as f32;
        let phi = std::f32::consts::PI * j as f32 / rings as f32;
        let n = Vec3::new(phi.sin() * theta.sin(), -phi.cos(), phi.sin() * theta.cos());
        (
            n * radius,
            n,
            Vec2::new(i as f32 / seg as f32, j as f32 / rings as f32),
        )
    };
    let mut out = Vec::with_capacity((2 * seg * rings) as usize);
    for j in 0..rings {
        for i in 0..seg {
            let a = point(i, j);
            let b = point(i + 1, j);
            let c = point(i + 1, j + 1);
            let d = point(i, j + 1);
            for t in [[a, c, b], [a, d, c]] {
                let p = t.map(|v| v.0);
                if (p[1] - p[0]).cross(p[2] - p[0]).length_squared() > 0.0 {
                    out.push(tri(p, t.map(|v| v.1), t.map(|v| v.2), material, object));
                }
            }
        }
    }
    out
}
