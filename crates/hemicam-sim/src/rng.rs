//! Counter-based random numbers: every value is a pure function of (seed, stream,
//! index), so a render is the same whatever the number of threads (pbrt-v4's
//! `StartPixelSample` idea, with a SplitMix64-style hash).

/// Mixes a 64-bit value (SplitMix64's finaliser).
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A small generator seeded from a tuple of counters.
#[derive(Clone, Copy, Debug)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A generator for (seed, a, b): e.g. (seed, camera, pixel).
    #[inline]
    pub fn new(seed: u64, a: u64, b: u64) -> Self {
        let s = mix64(seed ^ mix64(a.wrapping_add(0x9e37_79b9_7f4a_7c15) ^ mix64(b)));
        Rng { state: s }
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix64(self.state)
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in 0..n (n ≥ 1), by the multiply-high reduction.
    #[inline]
    pub fn below(&mut self, n: u32) -> u32 {
        (((self.next_u64() >> 32) * n as u64) >> 32) as u32
    }

    /// Shuffles `v` in place (Fisher–Yates).
    pub fn shuffle(&mut self, v: &mut [u32]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i as u32 + 1) as usize;
            v.swap(i, j);
        }
    }

    /// Uniform in [lo, hi).
    #[inline]
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// A uniformly random unit vector.
    pub fn unit_vector(&mut self) -> nalgebra::Vector3<f64> {
        let z = self.range(-1.0, 1.0);
        let a = self.range(0.0, std::f64::consts::TAU);
        let r = (1.0 - z * z).sqrt();
        nalgebra::Vector3::new(r * a.cos(), r * a.sin(), z)
    }
}

/// sin and cos of |x| ≤ π/4 by their Taylor series (errors below 4·10⁻⁷ and 3·10⁻⁸).
#[inline]
fn sincos_quarter(x: f64) -> (f64, f64) {
    // Horner form with multiplications only (x / 6.0 would be a division).
    const S3: f64 = -1.0 / 6.0;
    const S5: f64 = 1.0 / 120.0;
    const S7: f64 = -1.0 / 5040.0;
    const C2: f64 = -0.5;
    const C4: f64 = 1.0 / 24.0;
    const C6: f64 = -1.0 / 720.0;
    const C8: f64 = 1.0 / 40320.0;
    let x2 = x * x;
    let s = x * (1.0 + x2 * (S3 + x2 * (S5 + x2 * S7)));
    let c = 1.0 + x2 * (C2 + x2 * (C4 + x2 * (C6 + x2 * C8)));
    (s, c)
}

/// [`concentric_disk`] without a libm call: its angles stay within ±π/4 of an axis,
/// where a short series is exact to 10⁻⁶ of the radius.
#[inline]
pub fn concentric_disk_fast(u: f64, v: f64) -> (f64, f64) {
    let (a, b) = (2.0 * u - 1.0, 2.0 * v - 1.0);
    if a == 0.0 && b == 0.0 {
        return (0.0, 0.0);
    }
    if a.abs() > b.abs() {
        let (s, c) = sincos_quarter(std::f64::consts::FRAC_PI_4 * (b / a));
        (a * c, a * s)
    } else {
        // θ = π/2 − φ: cos θ = sin φ, sin θ = cos φ.
        let (s, c) = sincos_quarter(std::f64::consts::FRAC_PI_4 * (a / b));
        (b * s, b * c)
    }
}

/// Shirley–Chiu concentric map of the unit square onto the unit disk: keeps strata
/// compact, so stratified aperture samples stay stratified.
#[inline]
pub fn concentric_disk(u: f64, v: f64) -> (f64, f64) {
    let (a, b) = (2.0 * u - 1.0, 2.0 * v - 1.0);
    if a == 0.0 && b == 0.0 {
        return (0.0, 0.0);
    }
    let (r, theta) = if a.abs() > b.abs() {
        (a, std::f64::consts::FRAC_PI_4 * (b / a))
    } else {
        (
            b,
            std::f64::consts::FRAC_PI_2 - std::f64::consts::FRAC_PI_4 * (a / b),
        )
    };
    (r * theta.cos(), r * theta.sin())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_disk_matches_the_exact_map() {
        let mut rng = Rng::new(1, 2, 3);
        for _ in 0..10_000 {
            let (u, v) = (rng.uniform(), rng.uniform());
            let (a, b) = concentric_disk(u, v);
            let (c, d) = concentric_disk_fast(u, v);
            assert!((a - c).abs() < 1e-6 && (b - d).abs() < 1e-6, "{u} {v}");
            assert!(a * a + b * b <= 1.0 + 1e-9);
        }
    }
}
