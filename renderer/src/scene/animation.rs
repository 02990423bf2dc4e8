//! Motion of objects and lights over time: a scene file's rigid keyframes ([`Track`]) and an
//! asset's own node animation (glTF's channels of translation, rotation and scale, with step,
//! linear and cubic-spline interpolation, composed down the node hierarchy), skins that bend
//! a mesh with its joints ([`Skin`]), and morph targets whose weights move ([`Morph`]).
//!
//! Time is seconds (`frame / frames_per_second`). Before its first keyframe and after its last
//! a channel holds its first and last value, as a scene file's keyframes do, unless it loops
//! ([`Channel::looped`], a scene file's `animation_loop`), as glTF viewers play animations.

use std::sync::Arc;

use glam::{DAffine3, DQuat, DVec3, Vec3};

use super::{Track, Triangle};

/// How a channel's value runs between two keyframes (glTF's `interpolation`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    /// The earlier key's value until the next key.
    Step,
    /// Linear interpolation; rotations by slerp, the short way round.
    Linear,
    /// A cubic Hermite spline through the values with each key's in- and out-tangents (per
    /// second); rotations are normalised afterwards.
    CubicSpline,
}

/// A value a channel animates: a vector (translation, scale) or a rotation.
pub trait Animatable: Copy + std::fmt::Debug {
    /// The value a fraction `f` of the way from `a` to `b` ([`Interpolation::Linear`]).
    fn linear(a: Self, b: Self, f: f64) -> Self;
    /// `a * wa + b * wb + c * wc + d * wd`, component by component (the spline's terms).
    fn combine(terms: [(Self, f64); 4]) -> Self;
    /// The value made valid after the spline (a rotation normalised; `nearer`, the nearer
    /// key's value, where the spline passes through zero, as between opposite keys).
    fn finish(self, nearer: Self) -> Self;
}

impl Animatable for DVec3 {
    fn linear(a: Self, b: Self, f: f64) -> Self {
        a.lerp(b, f)
    }
    fn combine(terms: [(Self, f64); 4]) -> Self {
        terms.iter().map(|(v, w)| *v * *w).sum()
    }
    fn finish(self, _: Self) -> Self {
        self
    }
}

impl Animatable for DQuat {
    fn linear(a: Self, b: Self, f: f64) -> Self {
        a.slerp(b, f)
    }
    fn combine(terms: [(Self, f64); 4]) -> Self {
        let v: glam::DVec4 = terms.iter().map(|(q, w)| glam::DVec4::from(*q) * *w).sum();
        DQuat::from_vec4(v)
    }
    fn finish(self, nearer: Self) -> Self {
        let length = self.length();
        if length > 1e-9 && length.is_finite() {
            self / length
        } else {
            nearer
        }
    }
}

impl Animatable for f64 {
    fn linear(a: Self, b: Self, f: f64) -> Self {
        a + (b - a) * f
    }
    fn combine(terms: [(Self, f64); 4]) -> Self {
        terms.iter().map(|(v, w)| v * w).sum()
    }
    fn finish(self, _: Self) -> Self {
        self
    }
}

/// Keyframed values of one property of one node.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel<T> {
    times: Vec<f64>,
    /// One per time, or for [`Interpolation::CubicSpline`] three per time: in-tangent, value,
    /// out-tangent.
    values: Vec<T>,
    interpolation: Interpolation,
    /// Seconds after which the channel starts again from time 0 ([`Channel::looped`]).
    period: Option<f64>,
}

impl<T: Animatable> Channel<T> {
    /// A channel from `times` (seconds, at least one, finite and strictly increasing) and
    /// their `values` (as many, or three times as many for a cubic spline); why not if not.
    pub fn new(
        times: Vec<f64>,
        values: Vec<T>,
        interpolation: Interpolation,
    ) -> Result<Self, String> {
        if times.is_empty() {
            return Err("has no keyframes; expected at least one".into());
        }
        if let Some(k) = times.iter().position(|t| !t.is_finite()) {
            return Err(format!(
                "has time {} at key {k}; expected finite seconds",
                times[k]
            ));
        }
        if let Some(k) = times.windows(2).position(|w| !(w[1] > w[0])) {
            return Err(format!(
                "has time {} at key {} after {} at key {k}; expected strictly increasing times",
                times[k + 1],
                k + 1,
                times[k]
            ));
        }
        let per_key = if interpolation == Interpolation::CubicSpline {
            3
        } else {
            1
        };
        if values.len() != per_key * times.len() {
            return Err(format!(
                "has {} values for {} keyframes; expected {}",
                values.len(),
                times.len(),
                per_key * times.len()
            ));
        }
        Ok(Channel {
            times,
            values,
            interpolation,
            period: None,
        })
    }

    /// The channel repeating every `period` seconds (its animation's length), from time 0:
    /// at time `t` it takes its value at `t` modulo `period`. A period that is not positive
    /// leaves it as it is.
    pub fn looped(mut self, period: f64) -> Self {
        if period > 0.0 && period.is_finite() {
            self.period = Some(period);
        }
        self
    }

    /// Key `k`'s value.
    fn value(&self, k: usize) -> T {
        match self.interpolation {
            Interpolation::CubicSpline => self.values[3 * k + 1],
            _ => self.values[k],
        }
    }

    /// The value at time `t` seconds (held before the first key and after the last; for a
    /// looped channel, at `t` modulo its period).
    pub fn at(&self, t: f64) -> T {
        let t = self.period.map_or(t, |p| t.rem_euclid(p));
        let times = &self.times;
        let last = times.len() - 1;
        if !(t > times[0]) {
            return self.value(0);
        }
        if t >= times[last] {
            return self.value(last);
        }
        let k = times.partition_point(|&x| x <= t) - 1;
        let dt = times[k + 1] - times[k];
        let s = (t - times[k]) / dt;
        match self.interpolation {
            Interpolation::Step => self.value(k),
            Interpolation::Linear => T::linear(self.value(k), self.value(k + 1), s),
            Interpolation::CubicSpline => {
                // glTF 2.0, Appendix C: p(s) = (2s^3 - 3s^2 + 1) v_k + (s^3 - 2s^2 + s) dt b_k
                // + (-2s^3 + 3s^2) v_k+1 + (s^3 - s^2) dt a_k+1, with b_k key k's out-tangent
                // and a_k+1 key k+1's in-tangent.
                let (s2, s3) = (s * s, s * s * s);
                let out_k = self.values[3 * k + 2];
                let in_next = self.values[3 * (k + 1)];
                T::combine([
                    (self.value(k), 2.0 * s3 - 3.0 * s2 + 1.0),
                    (out_k, (s3 - 2.0 * s2 + s) * dt),
                    (self.value(k + 1), -2.0 * s3 + 3.0 * s2),
                    (in_next, (s3 - s2) * dt),
                ])
                .finish(self.value(if s < 0.5 { k } else { k + 1 }))
            }
        }
    }
}

/// One animated node: its own transform at rest and the channels that replace its parts.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeTrack {
    /// The node's translation, rotation (unit) and scale where no channel animates them.
    pub rest: (DVec3, DQuat, DVec3),
    /// Translation channel, metres in the parent's frame.
    pub translation: Option<Channel<DVec3>>,
    /// Rotation channel (unit quaternions).
    pub rotation: Option<Channel<DQuat>>,
    /// Scale channel.
    pub scale: Option<Channel<DVec3>>,
}

impl NodeTrack {
    /// Parent from node at time `t` seconds: `T * R * S`, as glTF composes them.
    pub fn at(&self, t: f64) -> DAffine3 {
        let (t0, r0, s0) = self.rest;
        let tr = self.translation.as_ref().map_or(t0, |c| c.at(t));
        let r = self.rotation.as_ref().map_or(r0, |c| c.at(t));
        let s = self.scale.as_ref().map_or(s0, |c| c.at(t));
        DAffine3::from_scale_rotation_translation(s, r, tr)
    }
}

/// One step down a node hierarchy: a fixed transform or an animated node.
#[derive(Clone, Debug, PartialEq)]
pub enum Link {
    /// Parent from child, fixed.
    Fixed(DAffine3),
    /// Parent from child, animated.
    Node(Arc<NodeTrack>),
}

/// An asset's node animation of one mesh (or light): `world(t) = outer * links(t)`, the links
/// from the asset's root down to the node, posing geometry given in the node's own frame.
#[derive(Clone, Debug, PartialEq)]
pub struct NodeMotion {
    /// World from asset (the scene file's placement and the y-up turn), fixed.
    outer: DAffine3,
    outer_inverse: DAffine3,
    links: Vec<Link>,
}

impl NodeMotion {
    /// The motion of geometry under `links` (root first) placed in the world by the
    /// invertible `outer`.
    pub fn new(outer: DAffine3, links: Vec<Link>) -> Self {
        // Consecutive fixed links are multiplied once here, not at every frame.
        let mut merged: Vec<Link> = Vec::new();
        for link in links {
            match (merged.last_mut(), link) {
                (Some(Link::Fixed(a)), Link::Fixed(b)) => *a *= b,
                (_, link) => merged.push(link),
            }
        }
        NodeMotion {
            outer,
            outer_inverse: outer.inverse(),
            links: merged,
        }
    }

    /// Whether no link is animated.
    pub fn is_fixed(&self) -> bool {
        self.links.iter().all(|l| matches!(l, Link::Fixed(_)))
    }

    /// How geometry loaded at `outer` (the node's own coordinates placed by `outer` alone)
    /// moves at time `t`: `outer * links(t) * outer^-1`.
    pub fn at(&self, t: f64) -> DAffine3 {
        let chain = self.links.iter().fold(DAffine3::IDENTITY, |m, l| match l {
            Link::Fixed(f) => m * *f,
            Link::Node(n) => m * n.at(t),
        });
        self.outer * chain * self.outer_inverse
    }
}

/// How a moving object's triangles (or a light) move from where they were loaded: a scene
/// file's rigid keyframes applied after the asset's own node animation.
#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    /// The scene file's keyframes (world from object), rigid.
    pub track: Option<Track>,
    /// The asset's node animation.
    pub nodes: Option<NodeMotion>,
}

impl Motion {
    /// World from as-loaded at time `t` seconds.
    pub fn at(&self, t: f64) -> DAffine3 {
        let track = self
            .track
            .as_ref()
            .map_or(DAffine3::IDENTITY, |tr| tr.at(t));
        match &self.nodes {
            Some(n) => track * n.at(t),
            None => track,
        }
    }

    /// Whether the motion is rigid at every time (keyframes only): normals then turn with
    /// the rotation, and tangents kept in a triangle's frame stay valid.
    pub fn is_rigid(&self) -> bool {
        self.nodes.is_none()
    }
}

/// One joint of a [`Skin`]: how geometry loaded at the asset's outer transform moves with it,
/// `outer * joint(t) * inverse_bind * outer^-1`, with `joint(t)` the joint node's transform
/// from the asset's root.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// `outer * joint(t) * outer^-1`.
    pub nodes: NodeMotion,
    /// `outer * inverse_bind * outer^-1`, fixed.
    pub bind: DAffine3,
}

impl Joint {
    /// How geometry loaded at `outer` moves with this joint at time `t` seconds.
    pub fn at(&self, t: f64) -> DAffine3 {
        self.nodes.at(t) * self.bind
    }
}

/// Linear blend skinning of one mesh (glTF's skins): each vertex moves by the sum of its
/// joints' motions ([`Joint::at`]) weighted by its weights.
#[derive(Clone, Debug, PartialEq)]
pub struct Skin {
    joints: Vec<Joint>,
    /// Vertex `v`'s (joint, weight) pairs are `influences[starts[v]..starts[v + 1]]`.
    starts: Vec<u32>,
    influences: Vec<(u32, f64)>,
    /// Each triangle's corners as vertices, in the order of the skinned triangles.
    pub corners: Vec<[u32; 3]>,
    /// Whether each triangle is flat (its mesh has no normals): its corners then take the
    /// posed triangle's own normal, not each their own.
    pub flat: Vec<bool>,
}

impl Skin {
    /// A skin of `joints` with no vertices yet.
    pub fn new(joints: Vec<Joint>) -> Self {
        Skin {
            joints,
            starts: vec![0],
            influences: Vec::new(),
            corners: Vec::new(),
            flat: Vec::new(),
        }
    }

    /// The number of joints.
    pub fn joint_count(&self) -> usize {
        self.joints.len()
    }

    /// The number of vertices added.
    pub fn vertex_count(&self) -> usize {
        self.starts.len() - 1
    }

    /// Adds a vertex moved by `influences`, (joint, weight) pairs: joints below
    /// [`Skin::joint_count`], weights positive and summing to 1 (the caller checks both).
    pub fn add_vertex(&mut self, influences: impl IntoIterator<Item = (u32, f64)>) {
        self.influences.extend(influences);
        self.starts.push(self.influences.len() as u32);
    }

    /// Whether no joint moves over time, so that the skin poses its mesh once.
    pub fn is_static(&self) -> bool {
        self.joints.iter().all(|j| j.nodes.is_fixed())
    }

    /// Each vertex's motion at time `t` seconds, followed by `after`: `after * sum_j w_j *
    /// joint_j(t)`.
    pub fn vertex_motions(&self, t: f64, after: DAffine3) -> Vec<DAffine3> {
        let joints: Vec<DAffine3> = self.joints.iter().map(|j| after * j.at(t)).collect();
        self.starts
            .windows(2)
            .map(|w| {
                let mut m = DAffine3 {
                    matrix3: glam::DMat3::ZERO,
                    translation: DVec3::ZERO,
                };
                for &(joint, weight) in &self.influences[w[0] as usize..w[1] as usize] {
                    let j = &joints[joint as usize];
                    m.matrix3 += j.matrix3 * weight;
                    m.translation += j.translation * weight;
                }
                m
            })
            .collect()
    }
}

/// Morph targets whose weights an animation moves (glTF's `weights` channels): each
/// triangle corner's position and normal are its base's plus the targets' offsets, each times
/// its weight at the time.
#[derive(Clone, Debug, PartialEq)]
pub struct Morph {
    weights: Vec<Channel<f64>>,
    /// Each triangle corner's normal before the targets, placed as its triangle is but not
    /// normalised; zero for the geometric normal of the morphed corners.
    normals: Vec<[Vec3; 3]>,
    /// Per target, per triangle: each corner's (position, normal) offset, placed.
    offsets: Vec<Vec<[(Vec3, Vec3); 3]>>,
}

impl Morph {
    /// Morph targets with one weight channel per target and no triangles yet.
    pub fn new(weights: Vec<Channel<f64>>) -> Self {
        let offsets = vec![Vec::new(); weights.len()];
        Morph {
            weights,
            normals: Vec::new(),
            offsets,
        }
    }

    /// The number of targets.
    pub fn target_count(&self) -> usize {
        self.weights.len()
    }

    /// Adds a triangle: its corners' base `normals` (zero: geometric) and one (position,
    /// normal) offset per corner per target, all placed as the triangle is.
    pub fn add_triangle(
        &mut self,
        normals: [Vec3; 3],
        offsets: impl Fn(usize) -> [(Vec3, Vec3); 3],
    ) {
        self.normals.push(normals);
        for (j, list) in self.offsets.iter_mut().enumerate() {
            list.push(offsets(j));
        }
    }

    /// The triangles `base` (as loaded, one per added triangle) with the targets' offsets at
    /// time `t` seconds: positions moved, normals the base's plus the offsets, normalised (the
    /// loaded one where that leaves nothing); a flat corner's the moved triangle's geometric
    /// normal, on the side of its loaded one.
    pub fn apply(&self, base: &[Triangle], t: f64) -> Vec<Triangle> {
        let w: Vec<f32> = self.weights.iter().map(|c| c.at(t) as f32).collect();
        base.iter()
            .enumerate()
            .map(|(i, tri)| {
                let mut out = *tri;
                let mut normals = self.normals[i];
                for (offsets, &w) in self.offsets.iter().zip(&w).filter(|(_, w)| **w != 0.0) {
                    for ((p, n), (dp, dn)) in out.p.iter_mut().zip(&mut normals).zip(offsets[i]) {
                        *p += dp * w;
                        *n += dn * w;
                    }
                }
                let ng = (out.p[1] - out.p[0]).cross(out.p[2] - out.p[0]);
                for (k, n) in out.n.iter_mut().enumerate() {
                    // The geometric normal on the loaded one's side (a mirror turns it).
                    let m = if self.normals[i][k] != Vec3::ZERO {
                        normals[k]
                    } else if ng.dot(tri.n[k]) < 0.0 {
                        -ng
                    } else {
                        ng
                    };
                    let m = m.normalize_or_zero();
                    *n = if m == Vec3::ZERO { tri.n[k] } else { m };
                }
                out
            })
            .collect()
    }
}

/// Which of a glTF asset's animations play and whether they loop (a scene file's
/// `animation` and `animation_loop`).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Playback {
    /// Which animations play.
    pub choice: AnimationChoice,
    /// Whether each starts again from time 0 at its end (the last key time among its
    /// channels), as glTF viewers play them; else each holds its last pose.
    pub looped: bool,
}

/// Which of a glTF asset's animations play (a scene file's `animation`).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub enum AnimationChoice {
    /// All of them at once (the default); two animating the same node property is an error.
    #[default]
    All,
    /// None: the nodes keep their own transforms.
    None,
    /// The one with this name.
    Named(String),
    /// The one at this index.
    Index(usize),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: DVec3, b: DVec3) -> bool {
        (a - b).length() < 1e-12
    }

    /// A morphed triangle without normals takes its geometric normal on the side of the
    /// loaded one, which a mirror puts behind its winding.
    #[test]
    fn flat_morphed_normals_keep_their_side() {
        let tri = Triangle {
            n: [Vec3::NEG_Z; 3],
            ..super::super::unit_triangle()
        };
        let weight = Channel::new(vec![0.0], vec![1.0], Interpolation::Step).unwrap();
        let mut morph = Morph::new(vec![weight]);
        // Corner 1 moves along x: the triangle keeps its plane and winding.
        morph.add_triangle([Vec3::ZERO; 3], |_| {
            [
                (Vec3::ZERO, Vec3::ZERO),
                (Vec3::X, Vec3::ZERO),
                (Vec3::ZERO, Vec3::ZERO),
            ]
        });
        let out = morph.apply(&[tri], 0.0);
        assert_eq!(out[0].p[1], Vec3::new(2.0, 0.0, 0.0));
        assert_eq!(out[0].n, [Vec3::NEG_Z; 3]);
    }

    /// A looped channel takes its value at the time modulo its period, from time 0: held
    /// before its first key and after its last within each period.
    #[test]
    fn looped_channels_repeat_from_time_zero() {
        let c = Channel::new(vec![0.5, 1.5], vec![1.0, 3.0], Interpolation::Linear).unwrap();
        assert_eq!(c.at(2.5), 3.0);
        let looped = c.clone().looped(2.0);
        for (t, want) in [
            (0.25, 1.0),
            (1.0, 2.0),
            (1.9, 3.0),
            (2.5, 1.0),
            (3.0, 2.0),
            (4.0, 1.0),
            (5.75, 3.0),
        ] {
            assert_eq!(looped.at(t), want, "t = {t}");
        }
        assert_eq!(c.clone().looped(0.0), c);
    }

    /// Step, linear and cubic-spline values against the formulas worked by hand.
    #[test]
    fn channels_interpolate_as_gltf_defines() {
        let v = |x: f64| DVec3::new(x, 2.0 * x, 0.0);
        let step = Channel::new(vec![1.0, 3.0], vec![v(1.0), v(5.0)], Interpolation::Step).unwrap();
        let linear =
            Channel::new(vec![1.0, 3.0], vec![v(1.0), v(5.0)], Interpolation::Linear).unwrap();
        for (t, s, l) in [
            (0.0, 1.0, 1.0),
            (1.0, 1.0, 1.0),
            (1.5, 1.0, 2.0),
            (2.9, 1.0, 4.8),
            (3.0, 5.0, 5.0),
            (9.0, 5.0, 5.0),
        ] {
            assert!(close(step.at(t), v(s)), "step at {t}: {}", step.at(t));
            assert!(close(linear.at(t), v(l)), "linear at {t}: {}", linear.at(t));
        }
        // Keys at 0 s (value 0, out-tangent 2 per second) and 2 s (value 1, in-tangent -1):
        // at s = 1/4 of the 2 s span the Hermite weights are 27/32, 9/64, 5/32 and -3/64, so
        // the value is 9/64 * 2 * 2 + 5/32 * 1 - 3/64 * 2 * (-1) = 0.8125.
        let x = |x: f64| DVec3::new(x, 0.0, 0.0);
        let spline = Channel::new(
            vec![0.0, 2.0],
            vec![x(7.0), x(0.0), x(2.0), x(-1.0), x(1.0), x(9.0)],
            Interpolation::CubicSpline,
        )
        .unwrap();
        assert!(close(spline.at(0.5), x(0.8125)), "{}", spline.at(0.5));
        assert!(close(spline.at(0.0), x(0.0)) && close(spline.at(2.0), x(1.0)));
        assert!(close(spline.at(-1.0), x(0.0)) && close(spline.at(5.0), x(1.0)));
    }

    /// Rotations: slerp the short way round, and a spline's result normalised.
    #[test]
    fn rotations_slerp_the_short_way_and_splines_are_normalised() {
        let about_y = |deg: f64| DQuat::from_rotation_y(deg.to_radians());
        let c = Channel::new(
            vec![0.0, 1.0],
            // 350 degrees is -10: the short way from 10 passes through 0.
            vec![about_y(10.0), about_y(350.0)],
            Interpolation::Linear,
        )
        .unwrap();
        let half = c.at(0.5) * DVec3::X;
        assert!(close(half, DVec3::X), "{half}");
        let quarter = c.at(0.25) * DVec3::X;
        assert!(close(quarter, about_y(5.0) * DVec3::X), "{quarter}");
        let zero = DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0);
        let s = Channel::new(
            vec![0.0, 1.0],
            vec![zero, about_y(0.0), zero, zero, about_y(90.0), zero],
            Interpolation::CubicSpline,
        )
        .unwrap();
        let mid = s.at(0.5);
        assert!((mid.length() - 1.0).abs() < 1e-12, "{mid}");
        // Equal weights 1/2 on the two values: their normalised sum, 45 degrees.
        assert!(close(mid * DVec3::X, about_y(45.0) * DVec3::X), "{mid}");
        // Between opposite keys (the same rotation) the spline passes through zero halfway:
        // the nearer key there, not NaN.
        let q = about_y(30.0);
        let s = Channel::new(
            vec![0.0, 1.0],
            vec![zero, q, zero, zero, -q, zero],
            Interpolation::CubicSpline,
        )
        .unwrap();
        let mid = s.at(0.5);
        assert!(close(mid * DVec3::X, q * DVec3::X), "{mid}");
    }

    #[test]
    fn bad_channels_are_refused() {
        let v = DVec3::ZERO;
        let e = |t: Vec<f64>, n: usize, i| Channel::new(t, vec![v; n], i).unwrap_err();
        assert!(e(vec![], 0, Interpolation::Linear).contains("no keyframes"));
        assert!(e(vec![0.0, 0.0], 2, Interpolation::Linear).contains("strictly increasing"));
        assert!(e(vec![1.0, 0.5], 2, Interpolation::Step).contains("key 1 after 1"));
        assert!(e(vec![0.0, f64::NAN], 2, Interpolation::Linear).contains("finite"));
        assert!(e(vec![0.0, 1.0], 2, Interpolation::CubicSpline).contains("expected 6"));
    }

    /// A child spun about its parent's y axis while the parent slides along x, placed by an
    /// outer turn: the motion of geometry loaded at `outer` alone.
    #[test]
    fn node_motion_composes_down_the_hierarchy() {
        let slide = NodeTrack {
            rest: (DVec3::ZERO, DQuat::IDENTITY, DVec3::ONE),
            translation: Some(
                Channel::new(
                    vec![0.0, 1.0],
                    vec![DVec3::ZERO, DVec3::new(4.0, 0.0, 0.0)],
                    Interpolation::Linear,
                )
                .unwrap(),
            ),
            rotation: None,
            scale: None,
        };
        let spin = NodeTrack {
            rest: (
                DVec3::new(0.0, 0.0, 1.0),
                DQuat::IDENTITY,
                // Not uniform: T * S * R would put the point at z = -3 instead of -2 below.
                DVec3::new(2.0, 1.0, 3.0),
            ),
            translation: None,
            rotation: Some(
                Channel::new(
                    vec![0.0, 1.0],
                    vec![
                        DQuat::IDENTITY,
                        DQuat::from_rotation_y(std::f64::consts::PI),
                    ],
                    Interpolation::Linear,
                )
                .unwrap(),
            ),
            scale: None,
        };
        let outer = DAffine3::from_rotation_x(std::f64::consts::PI);
        let m = NodeMotion::new(
            outer,
            vec![
                Link::Node(Arc::new(slide)),
                Link::Fixed(DAffine3::IDENTITY),
                Link::Fixed(DAffine3::from_translation(DVec3::Y)),
                Link::Node(Arc::new(spin)),
            ],
        );
        assert_eq!(m.links.len(), 3, "the fixed links merged");
        // Node-frame point (1, 0, 0) at t = 0.5: spun 90 degrees about y to (0, 0, -1),
        // scaled by 2 to (0, 0, -2), moved to (0, 0, -1) by the child's translation, up 1 to
        // (0, 1, -1), slid by 2 to (2, 1, -1), turned by outer to (2, -1, 1).
        let loaded = outer.transform_point3(DVec3::X);
        let at = m.at(0.5).transform_point3(loaded);
        assert!(close(at, DVec3::new(2.0, -1.0, 1.0)), "{at}");
        let motion = Motion {
            track: None,
            nodes: Some(m),
        };
        assert!(!motion.is_rigid());
        assert!(close(motion.at(0.5).transform_point3(loaded), at));
    }
}
