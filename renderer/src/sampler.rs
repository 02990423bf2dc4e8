//! Counter-based random numbers: every stream is a pure function of (frame, camera, pixel,
//! sample), so images are bit-identical whatever the thread count or tile order.

/// SplitMix64's finaliser: a strong 64-bit mix.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The `camera` key of [`Rng::new`] for a rig camera named `name` (its name's 32-bit FNV-1a
/// hash): a camera draws the same numbers whichever other cameras are rendered with it and in
/// whatever order (`rigtrace capture --cameras`).
pub fn camera_stream(name: &str) -> u32 {
    name.bytes().fold(0x811C_9DC5u32, |h, b| {
        (h ^ u32::from(b)).wrapping_mul(0x0100_0193)
    })
}

/// A uniform number in [0, 1) that is a pure function of `keys`: for draws that must come
/// out the same wherever and in whatever order they are made (a ray's draw for a
/// semi-transparent triangle, in every query that traces that ray).
pub fn hashed_f32(keys: impl IntoIterator<Item = u64>) -> f32 {
    let h = keys
        .into_iter()
        .fold(0xA1FA_0000_0000_0000, |h, k| mix(h ^ k));
    (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

/// A small random stream (SplitMix64) keyed by its coordinates.
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// The stream of sample `sample` of pixel `pixel` (row-major index) of camera `camera` in
    /// frame `frame`.
    pub fn new(frame: u32, camera: u32, pixel: u64, sample: u32) -> Self {
        let mut h = mix(frame as u64 ^ 0x5EED_0000_0000_0000);
        h = mix(h ^ camera as u64);
        h = mix(h ^ pixel);
        h = mix(h ^ sample as u64);
        Rng { state: h }
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.state)
    }

    /// A uniform number in [0, 1).
    #[inline]
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    /// A uniform number in [0, 1), f64.
    #[inline]
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_streams_are_fnv1a_of_the_name() {
        // FNV-1a's published 32-bit test values.
        assert_eq!(camera_stream(""), 0x811C_9DC5);
        assert_eq!(camera_stream("a"), 0xE40C_292C);
        assert_eq!(camera_stream("foobar"), 0xBF9C_F968);
    }

    /// Hashed draws are the same for the same keys, and uniform over 16 bins for keys that
    /// differ in one low bit (as neighbouring rays' float bits do).
    #[test]
    fn hashed_draws_are_pure_and_uniform() {
        assert_eq!(hashed_f32([1, 2, 3]), hashed_f32([1, 2, 3]));
        assert_ne!(hashed_f32([1, 2, 3]), hashed_f32([1, 2, 4]));
        assert_ne!(hashed_f32([1, 2, 3]), hashed_f32([3, 2, 1]));
        const N: u64 = 64_000;
        let mut bins = [0u32; 16];
        for k in 0..N {
            let x = hashed_f32([0x3F80_0000_3F80_0000 + k, 7]);
            assert!((0.0..1.0).contains(&x));
            bins[(x * 16.0) as usize] += 1;
        }
        // Each bin holds 4000 on average, with a standard deviation of about 61.
        for (b, &n) in bins.iter().enumerate() {
            assert!((n as f64 - 4000.0).abs() < 5.0 * 61.0, "bin {b}: {n}");
        }
    }

    #[test]
    fn streams_depend_only_on_their_key() {
        let a: Vec<u64> = (0..4).map(|_| Rng::new(1, 2, 3, 4).next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(
            Rng::new(1, 2, 3, 4).next_u64(),
            Rng::new(1, 2, 3, 5).next_u64()
        );
        assert_ne!(
            Rng::new(1, 2, 3, 4).next_u64(),
            Rng::new(0, 2, 3, 4).next_u64()
        );
        let mut r = Rng::new(0, 0, 0, 0);
        let mean = (0..100_000).map(|_| r.next_f32() as f64).sum::<f64>() / 100_000.0;
        assert!((mean - 0.5).abs() < 0.01);
    }
}
