//! Built-in shapes, tessellated, in local coordinates (metres; the scene file's transform puts
//! them in the world). Texture coordinates span [0, 1] over each shape, with (0, 0) the
//! image's top-left corner: seen from the side its normal faces, every face shows its image
//! unmirrored (image right x image down points into the surface), the side faces of a box and
//! the sphere with the image's top up (-y).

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

/// A quad with corners `o`, `o + u`, `o + u + v`, `o + v`, facing `normal`; texture
/// coordinate u runs along `u`, v along `v`.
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
/// origin, facing -y (up in the y-down world: a floor). Its image reads from above with the
/// image's top toward +z (texture u along +x, v along -z).
pub fn plane(size: [f32; 2], material: u32, object: u32) -> Vec<Triangle> {
    let (a, b) = (size[0] / 2.0, size[1] / 2.0);
    quad(
        Vec3::new(-a, 0.0, b),
        Vec3::new(size[0], 0.0, 0.0),
        Vec3::new(0.0, 0.0, -size[1]),
        Vec3::NEG_Y,
        material,
        object,
    )
    .to_vec()
}

/// An axis-aligned box of `size` centred at the origin, normals outward. Each face shows the
/// whole image as seen from outside: the side faces with its top up (-y), the top face (-y)
/// as [`plane`] does, the bottom face (+y) seen from below with its top toward -z.
pub fn cuboid(size: [f32; 3], material: u32, object: u32) -> Vec<Triangle> {
    let s = Vec3::from_array(size);
    // (outward normal, image right, image down), unit.
    let faces = [
        (Vec3::Z, Vec3::NEG_X, Vec3::Y),
        (Vec3::NEG_Z, Vec3::X, Vec3::Y),
        (Vec3::X, Vec3::Z, Vec3::Y),
        (Vec3::NEG_X, Vec3::NEG_Z, Vec3::Y),
        (Vec3::NEG_Y, Vec3::X, Vec3::NEG_Z),
        (Vec3::Y, Vec3::X, Vec3::Z),
    ];
    let mut out = Vec::with_capacity(12);
    for (n, right, down) in faces {
        let (u, v) = (right * s, down * s);
        let o = n * s / 2.0 - u / 2.0 - v / 2.0;
        out.extend(quad(o, u, v, n, material, object));
    }
    out
}

/// A UV sphere of `radius` centred at the origin with `segments` around (at least 8) and
/// `segments / 2` from pole to pole, with smooth (radial) normals. Its texture is an
/// equirect image seen from outside, as a globe: v from the top pole (-y, v = 0) down, u
/// around eastward (to the right of a viewer outside), 0 and 1 on the +z meridian.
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
            Vec2::new(1.0 - i as f32 / seg as f32, j as f32 / rings as f32),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every triangle of every shape maps its texture unmirrored: with T and B the surface
    /// directions of growing u and v (image right and image down), T x B points into the
    /// surface, against the outward normal.
    #[test]
    fn shapes_show_their_images_unmirrored() {
        let shapes = [
            ("plane", plane([2.0, 3.0], 0, 1)),
            ("box", cuboid([1.0, 2.0, 3.0], 0, 1)),
            ("sphere", sphere(1.5, 16, 0, 1)),
        ];
        for (name, tris) in shapes {
            // (Slivers at the sphere's poles, from rounding, have no direction to check.)
            for t in tris
                .iter()
                .filter(|t| (t.p[1] - t.p[0]).cross(t.p[2] - t.p[0]).length() > 1e-6)
            {
                // p = p0 + T (u - u0) + B (v - v0) on the triangle: solve for T and B.
                let (e1, e2) = (t.p[1] - t.p[0], t.p[2] - t.p[0]);
                let (d1, d2) = (t.uv[1] - t.uv[0], t.uv[2] - t.uv[0]);
                let det = d1.x * d2.y - d2.x * d1.y;
                assert!(det.abs() > 1e-9, "{name}: degenerate uv {:?}", t.uv);
                let tangent = (e1 * d2.y - e2 * d1.y) / det;
                let bitangent = (e2 * d1.x - e1 * d2.x) / det;
                let outward = t.n[0] + t.n[1] + t.n[2];
                assert!(
                    tangent.cross(bitangent).dot(outward) < 0.0,
                    "{name}: a mirrored triangle at {:?}",
                    t.p
                );
            }
        }
    }

    /// Known points: the plane's image top-left corner is at (-x, +z); the box's +z face has
    /// its top-left at (+x, -y); the sphere's +z meridian has u = 0 (or 1) and u grows
    /// toward -x.
    #[test]
    fn shapes_put_their_images_corners_where_documented() {
        let at = |tris: &[Triangle], p: Vec3| {
            tris.iter()
                .flat_map(|t| (0..3).map(move |k| (t.p[k], t.uv[k])))
                .find(|(q, _)| (*q - p).length() < 1e-5)
                .map(|(_, uv)| uv)
        };
        let p = plane([2.0, 4.0], 0, 1);
        assert_eq!(at(&p, Vec3::new(-1.0, 0.0, 2.0)), Some(Vec2::ZERO));
        assert_eq!(at(&p, Vec3::new(1.0, 0.0, -2.0)), Some(Vec2::ONE));
        let b = cuboid([2.0, 2.0, 2.0], 0, 1);
        let front: Vec<Triangle> = b.iter().filter(|t| t.n[0] == Vec3::Z).cloned().collect();
        assert_eq!(at(&front, Vec3::new(1.0, -1.0, 1.0)), Some(Vec2::ZERO));
        assert_eq!(at(&front, Vec3::new(-1.0, 1.0, 1.0)), Some(Vec2::ONE));
        let s = sphere(1.0, 16, 0, 1);
        // On the equator: +z, then an eighth of a turn toward -x (theta = -pi/4).
        let r = std::f32::consts::FRAC_1_SQRT_2;
        let u0 = at(&s, Vec3::new(0.0, 0.0, 1.0)).unwrap();
        assert!(u0.x == 0.0 || u0.x == 1.0, "{u0}");
        assert_eq!(u0.y, 0.5);
        let east = at(&s, Vec3::new(-r, 0.0, r)).unwrap();
        assert!((east.x - 0.125).abs() < 1e-6, "{east}");
    }
}
