//! `Sha256Digest`: the only client-derived value that ever becomes part of a blob path.
//!
//! Parsing accepts lowercase or uppercase hex (64 digits), plain base64 (tus `Upload-Checksum`)
//! and the RFC 9530 dictionary member form `sha-256=:BASE64:`. It knows nothing of HTTP headers
//! beyond that one member.

use std::fmt;
use std::str::FromStr;

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD;

/// A SHA-256 digest. `Display` prints 64 lowercase hex digits.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Sha256Digest([u8; 32]);

/// Why a string is not a SHA-256 digest.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DigestParseError {
    /// Hex form with the wrong number of characters.
    #[error("a SHA-256 digest has 64 hex digits, got {actual} characters")]
    WrongHexLength {
        /// Characters given.
        actual: usize,
    },
    /// Hex form containing a character outside `0-9a-fA-F`.
    #[error("invalid hex character {character:?} at position {position}")]
    NotHex {
        /// The offending character.
        character: char,
        /// Its character index in the input.
        position: usize,
    },
    /// Not valid standard (padded) base64.
    #[error("invalid base64: {0}")]
    Base64(String),
    /// Base64 decoded to something other than 32 bytes.
    #[error("a SHA-256 digest is 32 bytes, base64 decoded to {actual}")]
    WrongByteLength {
        /// Bytes decoded.
        actual: usize,
    },
    /// Not of the form `sha-256=:BASE64:`.
    #[error("expected RFC 9530 form `sha-256=:BASE64:`")]
    NotRfc9530,
}

impl Sha256Digest {
    /// Wraps raw digest bytes.
    pub const fn from_bytes(bytes: [u8; 32]) -> Self {
        Self(bytes)
    }

    /// The raw digest bytes.
    pub const fn as_bytes(&self) -> &[u8; 32] {
        &self.0
    }

    /// Parses 64 hex digits (either case).
    pub fn from_hex(s: &str) -> Result<Self, DigestParseError> {
        if let Some((position, character)) =
            s.chars().enumerate().find(|(_, c)| !c.is_ascii_hexdigit())
        {
            return Err(DigestParseError::NotHex {
                character,
                position,
            });
        }
        if s.len() != 64 {
            return Err(DigestParseError::WrongHexLength { actual: s.len() });
        }
        let mut bytes = [0u8; 32];
        hex::decode_to_slice(s, &mut bytes)
            .map_err(|_| DigestParseError::WrongHexLength { actual: s.len() })?;
        Ok(Self(bytes))
    }

    /// Parses standard padded base64 of the 32 digest bytes (tus `Upload-Checksum: sha256 …`).
    pub fn from_base64(s: &str) -> Result<Self, DigestParseError> {
        let decoded = STANDARD
            .decode(s.trim())
            .map_err(|e| DigestParseError::Base64(e.to_string()))?;
        let bytes: [u8; 32] = decoded
            .try_into()
            .map_err(|v: Vec<u8>| DigestParseError::WrongByteLength { actual: v.len() })?;
        Ok(Self(bytes))
    }

    /// Parses one RFC 9530 dictionary member, `sha-256=:BASE64:` (surrounding whitespace allowed).
    /// Splitting a `Content-Digest`/`Repr-Digest` dictionary into members is the caller's job.
    pub fn from_rfc9530(s: &str) -> Result<Self, DigestParseError> {
        let inner = s
            .trim()
            .strip_prefix("sha-256=:")
            .and_then(|rest| rest.strip_suffix(':'))
            .ok_or(DigestParseError::NotRfc9530)?;
        Self::from_base64(inner)
    }

    /// 64 lowercase hex digits.
    pub fn to_hex(&self) -> String {
        hex::encode(self.0)
    }

    /// Standard padded base64 of the digest bytes.
    pub fn to_base64(&self) -> String {
        STANDARD.encode(self.0)
    }

    /// The RFC 9530 member `sha-256=:BASE64:`.
    pub fn to_rfc9530(&self) -> String {
        format!("sha-256=:{}:", self.to_base64())
    }
}

impl FromStr for Sha256Digest {
    type Err = DigestParseError;

    /// Same as [`Sha256Digest::from_hex`].
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::from_hex(s)
    }
}

impl fmt::Display for Sha256Digest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut buf = [0u8; 64];
        // Encoding 32 bytes into a 64-byte buffer cannot fail.
        if hex::encode_to_slice(self.0, &mut buf).is_err() {
            return Err(fmt::Error);
        }
        f.write_str(std::str::from_utf8(&buf).map_err(|_| fmt::Error)?)
    }
}

impl fmt::Debug for Sha256Digest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Sha256Digest({self})")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // SHA-256 of "abc" (FIPS 180-2 example).
    const ABC_HEX: &str = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";
    const ABC_B64: &str = "ungWv48Bz+pBQUDeXa4iI7ADYaOWF3qctBD/YfIAFa0=";

    #[test]
    fn hex_round_trip_and_lowercase_display() {
        let d = Sha256Digest::from_hex(&ABC_HEX.to_uppercase()).unwrap();
        assert_eq!(d.to_string(), ABC_HEX);
        assert_eq!(ABC_HEX.parse::<Sha256Digest>().unwrap(), d);
    }

    #[test]
    fn hex_errors_say_what_is_wrong() {
        assert_eq!(
            Sha256Digest::from_hex(&ABC_HEX[..63]),
            Err(DigestParseError::WrongHexLength { actual: 63 })
        );
        assert_eq!(
            Sha256Digest::from_hex(""),
            Err(DigestParseError::WrongHexLength { actual: 0 })
        );
        let long = format!("{ABC_HEX}00");
        assert_eq!(
            Sha256Digest::from_hex(&long),
            Err(DigestParseError::WrongHexLength { actual: 66 })
        );
        let mut bad = ABC_HEX.to_owned();
        bad.replace_range(10..11, "g");
        assert_eq!(
            Sha256Digest::from_hex(&bad),
            Err(DigestParseError::NotHex {
                character: 'g',
                position: 10
            })
        );
        // Path tricks are rejected as non-hex, before any length check.
        assert!(matches!(
            Sha256Digest::from_hex("../../etc/passwd"),
            Err(DigestParseError::NotHex { .. })
        ));
        assert!(matches!(
            Sha256Digest::from_hex(&format!("{}é", &ABC_HEX[..62])),
            Err(DigestParseError::NotHex { .. })
        ));
    }

    #[test]
    fn base64_and_rfc9530_forms() {
        let d = Sha256Digest::from_hex(ABC_HEX).unwrap();
        assert_eq!(Sha256Digest::from_base64(ABC_B64).unwrap(), d);
        assert_eq!(d.to_base64(), ABC_B64);
        let member = format!("sha-256=:{ABC_B64}:");
        assert_eq!(Sha256Digest::from_rfc9530(&member).unwrap(), d);
        assert_eq!(
            Sha256Digest::from_rfc9530(&format!("  {member} ")).unwrap(),
            d
        );
        assert_eq!(d.to_rfc9530(), member);
    }

    #[test]
    fn base64_and_rfc9530_errors() {
        assert_eq!(
            Sha256Digest::from_rfc9530(&format!("sha-512=:{ABC_B64}:")),
            Err(DigestParseError::NotRfc9530)
        );
        assert_eq!(
            Sha256Digest::from_rfc9530(&format!("sha-256={ABC_B64}")),
            Err(DigestParseError::NotRfc9530)
        );
        assert!(matches!(
            Sha256Digest::from_rfc9530("sha-256=:not base64!:"),
            Err(DigestParseError::Base64(_))
        ));
        // 16 bytes of valid base64: right encoding, wrong size.
        assert_eq!(
            Sha256Digest::from_base64("AAAAAAAAAAAAAAAAAAAAAA=="),
            Err(DigestParseError::WrongByteLength { actual: 16 })
        );
    }
}
