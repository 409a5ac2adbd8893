//! Framing: `COBS(payload ‖ CRC-16/CCITT-FALSE(payload) as little-endian) ‖ 0x00`.
//!
//! COBS removes every 0x00 from the encoded bytes, so 0x00 marks frame ends
//! unambiguously: a flipped or lost byte corrupts at most the frame it is in
//! (its CRC fails, or COBS decoding fails), and the decoder is back in step
//! at the next delimiter. Frames longer than [`MAX_FRAME`] are dropped whole,
//! so line noise can never grow the buffer without bound.

use alloc::vec::Vec;
use crc::{CRC_16_IBM_3740, Crc};
use prost::Message;

/// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout),
/// catalogued as CRC-16/IBM-3740; check value 0x29B1 for "123456789".
pub const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// Largest encoded frame accepted (without the delimiter).
pub const MAX_FRAME: usize = 256;

/// Encode a payload as one delimited frame.
pub fn encode(payload: &[u8]) -> Vec<u8> {
    let mut raw = Vec::with_capacity(payload.len() + 2);
    raw.extend_from_slice(payload);
    raw.extend_from_slice(&CRC16.checksum(payload).to_le_bytes());
    let mut out = cobs::encode_vec(&raw);
    out.push(0);
    out
}

/// Encode a protobuf message as one frame.
pub fn encode_message<M: Message>(message: &M) -> Vec<u8> {
    encode(&message.encode_to_vec())
}

/// Why a frame was discarded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// COBS decoding failed (a byte was lost or flipped).
    Cobs,
    /// Fewer than the two CRC bytes.
    TooShort,
    /// The checksum does not match.
    Crc,
    /// Longer than [`MAX_FRAME`] before a delimiter.
    Oversized,
}

/// Streaming decoder: feed bytes as they arrive, collect payloads and errors.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    overflow: bool,
}

/// Counts of what the decoder saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameCounters {
    pub frames_ok: u64,
    pub cobs_errors: u64,
    pub crc_errors: u64,
    pub oversized: u64,
}

impl FrameCounters {
    pub fn count(&mut self, result: &Result<Vec<u8>, FrameError>) {
        match result {
            Ok(_) => self.frames_ok += 1,
            Err(FrameError::Cobs) | Err(FrameError::TooShort) => self.cobs_errors += 1,
            Err(FrameError::Crc) => self.crc_errors += 1,
            Err(FrameError::Oversized) => self.oversized += 1,
        }
    }
}

impl Decoder {
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// Feed bytes; every completed frame (valid payload or error) is passed to `out`.
    pub fn feed(&mut self, bytes: &[u8], mut out: impl FnMut(Result<Vec<u8>, FrameError>)) {
        for &b in bytes {
            if b == 0 {
                if self.overflow {
                    out(Err(FrameError::Oversized));
                } else if !self.buf.is_empty() {
                    out(decode_frame(&self.buf));
                }
                self.buf.clear();
                self.overflow = false;
            } else if self.buf.len() >= MAX_FRAME {
                self.overflow = true;
            } else {
                self.buf.push(b);
            }
        }
    }
}

/// Decode one frame's bytes (without the delimiter).
pub fn decode_frame(encoded: &[u8]) -> Result<Vec<u8>, FrameError> {
    let raw = cobs::decode_vec(encoded).map_err(|_| FrameError::Cobs)?;
    if raw.len() < 2 {
        return Err(FrameError::TooShort);
    }
    let (payload, crc) = raw.split_at(raw.len() - 2);
    if CRC16.checksum(payload).to_le_bytes() != [crc[0], crc[1]] {
        return Err(FrameError::Crc);
    }
    Ok(payload.to_vec())
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::pb;
    use alloc::vec;
    use proptest::prelude::*;

    fn decode_all(bytes: &[u8]) -> Vec<Result<Vec<u8>, FrameError>> {
        let mut d = Decoder::new();
        let mut out = Vec::new();
        d.feed(bytes, |r| out.push(r));
        out
    }

    #[test]
    fn crc_is_ccitt_false() {
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
    }

    #[test]
    fn a_sample_round_trips_through_a_frame() {
        let frame = pb::McuFrame {
            body: Some(pb::mcu_frame::Body::Sample(pb::Sample {
                command_seq: 7,
                mcu_time_ms: 123_456,
                adc_raw: 1234,
                temp_centi_c: 5012,
                duty_permille: 300,
                fan: false,
                fault_flags: 0,
                channel: 1,
            })),
        };
        let bytes = encode_message(&frame);
        assert_eq!(
            bytes.iter().filter(|&&b| b == 0).count(),
            1,
            "only the delimiter is zero"
        );
        let decoded = decode_all(&bytes);
        assert_eq!(decoded.len(), 1);
        let payload = decoded[0].as_ref().unwrap();
        assert_eq!(pb::McuFrame::decode(payload.as_slice()).unwrap(), frame);
    }

    #[test]
    fn a_flipped_or_lost_byte_costs_exactly_one_frame() {
        let frames: Vec<Vec<u8>> = (0..5u8).map(|i| encode(&[i, 0, 1, 2, 3, i])).collect();
        let mut stream: Vec<u8> = frames.concat();
        // Flip a byte inside frame 1, drop a byte from frame 3.
        let f1 = frames[0].len() + 2;
        stream[f1] ^= 0x40;
        let f3 = frames[0].len() + frames[1].len() + frames[2].len() + 1;
        stream.remove(f3);
        let out = decode_all(&stream);
        assert_eq!(out.len(), 5);
        let ok: Vec<bool> = out.iter().map(|r| r.is_ok()).collect();
        assert_eq!(ok, vec![true, false, true, false, true]);
        assert_eq!(out[4].as_ref().unwrap(), &vec![4, 0, 1, 2, 3, 4]);
    }

    #[test]
    fn oversized_garbage_is_dropped_and_the_stream_recovers() {
        let mut stream = vec![0x55; MAX_FRAME * 3];
        stream.push(0);
        stream.extend(encode(b"ok"));
        let out = decode_all(&stream);
        assert_eq!(out, vec![Err(FrameError::Oversized), Ok(b"ok".to_vec())]);
        let mut c = FrameCounters::default();
        out.iter().for_each(|r| c.count(r));
        assert_eq!((c.frames_ok, c.oversized), (1, 1));
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
            let _ = decode_all(&bytes);
        }

        #[test]
        fn encode_then_decode_round_trips(payloads in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..200), 1..8)) {
            let stream: Vec<u8> = payloads.iter().flat_map(|p| encode(p)).collect();
            let out = decode_all(&stream);
            let back: Vec<Vec<u8>> = out.into_iter().map(|r| r.unwrap()).collect();
            prop_assert_eq!(back, payloads);
        }

        #[test]
        fn noise_between_frames_never_loses_a_good_frame(noise in proptest::collection::vec(any::<u8>(), 0..64), payload in proptest::collection::vec(any::<u8>(), 0..100)) {
            let mut stream = noise.clone();
            stream.push(0);
            stream.extend(encode(&payload));
            let out = decode_all(&stream);
            prop_assert_eq!(out.last().cloned(), Some(Ok(payload)));
        }
    }
}
