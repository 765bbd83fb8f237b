//! H.264 NAL unit framing: Annex B start codes (what OpenH264 speaks) and the length-prefixed
//! form MP4 `avc1` samples use. Pure byte shuffling; no parsing beyond the NAL header.

use crate::error::{Result, corrupt};

/// NAL unit type of an IDR (instantaneous decoder refresh) slice.
pub(crate) const NAL_IDR: u8 = 5;
/// NAL unit type of a sequence parameter set.
pub(crate) const NAL_SPS: u8 = 7;
/// NAL unit type of a picture parameter set.
pub(crate) const NAL_PPS: u8 = 8;

/// The 4-byte Annex B start code written before every NAL unit handed to the decoder.
const START_CODE: [u8; 4] = [0, 0, 0, 1];

/// The `nal_unit_type` field (low five bits of the first byte); `None` for an empty unit.
pub(crate) fn nal_type(nal: &[u8]) -> Option<u8> {
    nal.first().map(|b| b & 0x1f)
}

/// Splits an Annex B byte stream into NAL units without their start codes.
///
/// Both 3- and 4-byte start codes are accepted; trailing zero bytes before the next start code
/// are stream padding (`trailing_zero_8bits`) and are dropped, since a NAL unit never ends in 0.
pub(crate) fn split_annex_b(stream: &[u8]) -> Vec<&[u8]> {
    let mut starts = Vec::new();
    let mut i = 0;
    while i + 3 <= stream.len() {
        if stream[i] == 0 && stream[i + 1] == 0 && stream[i + 2] == 1 {
            starts.push((i, i + 3));
            i += 3;
        } else {
            i += 1;
        }
    }
    let mut nals = Vec::with_capacity(starts.len());
    for (k, &(_, body_start)) in starts.iter().enumerate() {
        let body_end = starts.get(k + 1).map_or(stream.len(), |&(next, _)| next);
        let mut nal = &stream[body_start..body_end];
        while let [rest @ .., 0] = nal {
            nal = rest;
        }
        if !nal.is_empty() {
            nals.push(nal);
        }
    }
    nals
}

/// Appends `nal` to `out` with a 4-byte big-endian length prefix (the `avcC` length size we write).
pub(crate) fn push_length_prefixed(out: &mut Vec<u8>, nal: &[u8]) -> Result<()> {
    let len = u32::try_from(nal.len()).map_err(|_| corrupt("a NAL unit longer than 4 GiB"))?;
    out.extend_from_slice(&len.to_be_bytes());
    out.extend_from_slice(nal);
    Ok(())
}

/// Appends `nal` to `out` behind an Annex B start code.
pub(crate) fn push_annex_b(out: &mut Vec<u8>, nal: &[u8]) {
    out.extend_from_slice(&START_CODE);
    out.extend_from_slice(nal);
}

/// Converts one MP4 sample (NAL units each behind a `length_size`-byte big-endian length) to
/// Annex B, appending to `out`. `sample_index` only labels the error.
pub(crate) fn length_prefixed_to_annex_b(
    sample: &[u8],
    length_size: usize,
    sample_index: usize,
    out: &mut Vec<u8>,
) -> Result<()> {
    let mut rest = sample;
    while !rest.is_empty() {
        let Some((len_bytes, after)) = rest.split_at_checked(length_size) else {
            return Err(corrupt(format!(
                "sample {sample_index}: {} bytes left where a {length_size}-byte NAL length was expected",
                rest.len()
            )));
        };
        let len = len_bytes
            .iter()
            .fold(0usize, |acc, &b| (acc << 8) | usize::from(b));
        let Some((nal, after)) = after.split_at_checked(len) else {
            return Err(corrupt(format!(
                "sample {sample_index}: NAL unit of {len} bytes overruns the sample ({} bytes left)",
                after.len()
            )));
        };
        push_annex_b(out, nal);
        rest = after;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_three_and_four_byte_start_codes() {
        let stream = [
            0, 0, 0, 1, 0x67, 1, 2, 0, 0, 1, 0x68, 3, 0, 0, 0, 0, 1, 0x65, 4, 5,
        ];
        let nals = split_annex_b(&stream);
        assert_eq!(
            nals,
            vec![&[0x67, 1, 2][..], &[0x68, 3][..], &[0x65, 4, 5][..]]
        );
        assert_eq!(
            nals.iter().map(|n| nal_type(n)).collect::<Vec<_>>(),
            [Some(NAL_SPS), Some(NAL_PPS), Some(NAL_IDR)]
        );
    }

    #[test]
    fn length_prefixed_round_trip() {
        let mut sample = Vec::new();
        push_length_prefixed(&mut sample, &[0x65, 9, 9]).unwrap();
        push_length_prefixed(&mut sample, &[0x06, 1]).unwrap();
        let mut annex_b = Vec::new();
        length_prefixed_to_annex_b(&sample, 4, 0, &mut annex_b).unwrap();
        assert_eq!(annex_b, [0, 0, 0, 1, 0x65, 9, 9, 0, 0, 0, 1, 0x06, 1]);
        assert_eq!(
            split_annex_b(&annex_b),
            vec![&[0x65, 9, 9][..], &[0x06, 1][..]]
        );
    }

    #[test]
    fn truncated_length_prefixed_sample_is_corrupt() {
        let mut out = Vec::new();
        // A length of 10 with only 2 bytes of payload behind it.
        let err = length_prefixed_to_annex_b(&[0, 0, 0, 10, 0x65, 1], 4, 3, &mut out).unwrap_err();
        assert!(matches!(err, crate::MediaError::Corrupt { .. }), "{err}");
        // Fewer bytes than a length field.
        assert!(length_prefixed_to_annex_b(&[0, 0], 4, 3, &mut out).is_err());
        // Two-byte lengths are legal in avcC and must parse.
        out.clear();
        length_prefixed_to_annex_b(&[0, 1, 0x41], 2, 0, &mut out).unwrap();
        assert_eq!(out, [0, 0, 0, 1, 0x41]);
    }
}
