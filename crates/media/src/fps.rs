//! Frame rates as exact rationals, so 29.97 fps is 30000/1001 and never a rounded float.

use crate::error::{MediaError, Result};

/// A frame rate `num / den` frames per second, kept in lowest terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Fps {
    num: u64,
    den: u64,
}

impl Fps {
    /// `num / den` frames per second; both must be positive.
    pub fn new(num: u64, den: u64) -> Result<Self> {
        if num == 0 || den == 0 {
            return Err(MediaError::InvalidInput {
                what: format!(
                    "frame rate {num}/{den} must have a positive numerator and denominator"
                ),
            });
        }
        let g = gcd(num, den);
        Ok(Self {
            num: num / g,
            den: den / g,
        })
    }

    /// A whole number of frames per second.
    pub fn integer(fps: u32) -> Result<Self> {
        Self::new(u64::from(fps), 1)
    }

    /// NTSC's 30000/1001 (about 29.97) frames per second.
    pub const NTSC_30: Self = Self {
        num: 30_000,
        den: 1_001,
    };

    /// Numerator in lowest terms.
    pub fn num(self) -> u64 {
        self.num
    }

    /// Denominator in lowest terms.
    pub fn den(self) -> u64 {
        self.den
    }

    /// The rate as a float, for display and rough arithmetic only.
    pub fn as_f64(self) -> f64 {
        self.num as f64 / self.den as f64
    }
}

/// Greatest common divisor (Euclid); `gcd(0, x) == x`.
pub(crate) fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reduces_to_lowest_terms() {
        let fps = Fps::new(60_000, 2_002).unwrap();
        assert_eq!((fps.num(), fps.den()), (30_000, 1_001));
        assert_eq!(fps, Fps::NTSC_30);
        assert_eq!(Fps::new(90_000, 3_000).unwrap(), Fps::integer(30).unwrap());
    }

    #[test]
    fn rejects_zero() {
        assert!(Fps::new(0, 1).is_err());
        assert!(Fps::new(30, 0).is_err());
    }
}
