//! Fast number scanning shared by the text readers: whitespace-separated finite floats with
//! positions reported for errors.

/// Parses one finite float occupying all of `tok`. NaN and infinities are rejected.
pub(crate) fn parse_f64(tok: &[u8]) -> Option<f64> {
    match fast_float2::parse_partial::<f64, _>(tok) {
        Ok((v, n)) if n == tok.len() && v.is_finite() => Some(v),
        _ => None,
    }
}

/// Whether `b` separates tokens on a line.
#[inline]
pub(crate) fn is_blank(b: u8) -> bool {
    b == b' ' || b == b'\t' || b == b'\r'
}
