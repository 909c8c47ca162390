//! How a sample crosses a network link (the zenoh bridge): the [`MessageHeader`] as
//! [`HEADER_BYTES`] little-endian bytes, field by field in declaration order, then the
//! payload's bytes (`f32` payloads as little-endian floats).
//!
//! The encoding is explicit rather than a memory dump of the `#[repr(C)]` header so that
//! it does not depend on the hosts' byte order or padding. Decoding checks only the framing
//! (length, alignment, size limit); the receiver then applies the same validation as to a
//! local sample (header fields, layout, finiteness).

use crate::message::MessageHeader;

/// Encoded size of a [`MessageHeader`]: 4 u32, 6 u64, 8 u32.
pub const HEADER_BYTES: usize = 4 * 4 + 6 * 8 + 8 * 4;
/// Largest message a link may carry (header included); larger ones are rejected unread.
pub const MAX_WIRE_BYTES: usize = 256 << 20;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("message of {got} bytes is shorter than its {HEADER_BYTES}-byte header")]
    Truncated { got: usize },
    #[error("message of {got} bytes exceeds the link limit of {MAX_WIRE_BYTES}")]
    TooLarge { got: usize },
    #[error("f32 payload of {got} bytes is not a whole number of floats")]
    Misaligned { got: usize },
}

/// Header followed by raw payload bytes.
pub fn encode(header: &MessageHeader, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_BYTES + payload.len());
    encode_header(header, &mut out);
    out.extend_from_slice(payload);
    out
}

/// Header followed by the floats of `payload`, little-endian.
pub fn encode_f32(header: &MessageHeader, payload: &[f32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_BYTES + 4 * payload.len());
    encode_header(header, &mut out);
    for v in payload {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

fn encode_header(h: &MessageHeader, out: &mut Vec<u8>) {
    for v in [h.magic, h.version, h.kind, h.flags] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in [
        h.run_id,
        h.sender_id,
        h.incarnation,
        h.sequence,
        h.model_version,
        h.sent_unix_ns,
    ] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in h.dims {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Splits a received message into its header and payload bytes.
pub fn decode(bytes: &[u8]) -> Result<(MessageHeader, &[u8]), WireError> {
    if bytes.len() > MAX_WIRE_BYTES {
        return Err(WireError::TooLarge { got: bytes.len() });
    }
    if bytes.len() < HEADER_BYTES {
        return Err(WireError::Truncated { got: bytes.len() });
    }
    let (head, payload) = bytes.split_at(HEADER_BYTES);
    let mut words = head
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes(c.try_into().expect("chunks of 4 bytes")));
    let mut u32s = [0u32; 4];
    u32s.iter_mut()
        .for_each(|v| *v = words.next().expect("16 bytes"));
    let mut u64s = [0u64; 6];
    for v in &mut u64s {
        let (lo, hi) = (
            words.next().expect("8 bytes"),
            words.next().expect("8 bytes"),
        );
        *v = lo as u64 | (hi as u64) << 32;
    }
    let mut dims = [0u32; 8];
    dims.iter_mut()
        .for_each(|v| *v = words.next().expect("32 bytes"));
    let [magic, version, kind, flags] = u32s;
    let [run_id, sender_id, incarnation, sequence, model_version, sent_unix_ns] = u64s;
    let header = MessageHeader {
        magic,
        version,
        kind,
        flags,
        run_id,
        sender_id,
        incarnation,
        sequence,
        model_version,
        sent_unix_ns,
        dims,
    };
    Ok((header, payload))
}

/// The number of floats an `f32` payload of `bytes` holds.
pub fn f32_len(bytes: &[u8]) -> Result<usize, WireError> {
    if !bytes.len().is_multiple_of(4) {
        return Err(WireError::Misaligned { got: bytes.len() });
    }
    Ok(bytes.len() / 4)
}

/// Writes the little-endian floats of `bytes` into `out` (of length [`f32_len`]).
pub fn read_f32(bytes: &[u8], out: &mut [f32]) {
    for (v, c) in out.iter_mut().zip(bytes.chunks_exact(4)) {
        *v = f32::from_le_bytes(c.try_into().expect("chunks of 4 bytes"));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::MessageKind;

    fn header() -> MessageHeader {
        let mut h = MessageHeader::new(MessageKind::Episode, 0x0123_4567_89ab_cdef, 42, 7);
        h.flags = 1;
        h.sequence = u64::MAX - 3;
        h.model_version = 1 << 40;
        h.sent_unix_ns = 99;
        h.dims = [1, 2, 3, 4, 5, 6, 7, u32::MAX];
        h
    }

    #[test]
    fn header_and_payload_round_trip() {
        let payload = [1.5f32, -0.0, f32::MIN_POSITIVE, 3e38];
        let bytes = encode_f32(&header(), &payload);
        assert_eq!(bytes.len(), HEADER_BYTES + 16);
        let (h, rest) = decode(&bytes).unwrap();
        assert_eq!(h, header());
        let mut out = vec![0.0f32; f32_len(rest).unwrap()];
        read_f32(rest, &mut out);
        assert_eq!(
            out.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            payload.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        let raw = encode(&header(), b"abc");
        assert_eq!(decode(&raw).unwrap(), (header(), &b"abc"[..]));
    }

    #[test]
    fn the_layout_is_little_endian_in_field_order() {
        let bytes = encode(&header(), &[]);
        assert_eq!(&bytes[..4], &crate::message::MAGIC.to_le_bytes());
        assert_eq!(&bytes[16..24], &0x0123_4567_89ab_cdefu64.to_le_bytes());
        assert_eq!(&bytes[HEADER_BYTES - 4..], &u32::MAX.to_le_bytes());
    }

    #[test]
    fn framing_errors_are_named() {
        let bytes = encode_f32(&header(), &[1.0]);
        for cut in [0, 1, HEADER_BYTES - 1] {
            assert_eq!(
                decode(&bytes[..cut]),
                Err(WireError::Truncated { got: cut })
            );
        }
        let (_, rest) = decode(&bytes[..bytes.len() - 1]).unwrap();
        assert_eq!(f32_len(rest), Err(WireError::Misaligned { got: 3 }));
        let huge = vec![0u8; MAX_WIRE_BYTES + 1];
        assert_eq!(
            decode(&huge),
            Err(WireError::TooLarge {
                got: MAX_WIRE_BYTES + 1
            })
        );
    }
}
