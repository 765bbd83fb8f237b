//! A tiny deterministic pseudo-random generator for start vectors, tests and benchmarks.
//!
//! We need reproducible random numbers in a few places (Krylov start blocks, benchmark inputs) and nothing with
//! cryptographic or statistical pedigree, so SplitMix64 (Steele, Lea & Flood 2014) is written out here rather than
//! pulling in `rand` and its dependency tree.

/// SplitMix64: a 64-bit state generator with good equidistribution for non-cryptographic use.
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator seeded with `seed`; equal seeds give equal sequences.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The generator's whole state: `SplitMix64::new(g.state())` continues exactly where `g` is
    /// (what a checkpoint of a long computation keeps).
    pub fn state(&self) -> u64 {
        self.state
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform sample in `[0, 1)` with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform sample in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// An approximately standard normal sample (sum of four uniforms, rescaled); good enough for start vectors
    /// and noise in tests, where only symmetry and finite variance matter.
    pub fn normalish(&mut self) -> f64 {
        let s: f64 = (0..4).map(|_| self.next_f64()).sum();
        (s - 2.0) * 3.0f64.sqrt()
    }
}
