//! Frames of the delta log: `len: u32 LE`, `crc32(payload): u32 LE`, `payload`.

use crate::error::CutReason;

pub(crate) const FRAME_HEADER: usize = 8;

/// Largest payload a frame may carry (the wire's decode limit: a delta is a message).
pub(crate) const MAX_PAYLOAD: usize = sarp_wire::codec::MAX_MESSAGE_BYTES;

/// One frame around `payload`, as one buffer (one `write` call).
pub(crate) fn frame(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(FRAME_HEADER + payload.len());
    // Payloads are encoded deltas, far below MAX_PAYLOAD (checked by the caller).
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// What lies at one offset of a log.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum Next<'a> {
    /// A whole frame with a good checksum; the next one starts at `end`.
    Frame { payload: &'a [u8], end: usize },
    /// The end of the log, exactly at a frame boundary.
    End,
    /// Not a good frame: the log must be cut here.
    Bad(CutReason),
}

/// Reads the frame of `buf` that starts at `at`.
pub(crate) fn next(buf: &[u8], at: usize) -> Next<'_> {
    let rest = buf.get(at..).unwrap_or_default();
    if rest.is_empty() {
        return Next::End;
    }
    let Some((head, body)) = rest.split_first_chunk::<FRAME_HEADER>() else {
        return Next::Bad(CutReason::TornFrameHeader { have: rest.len() });
    };
    let [l0, l1, l2, l3, c0, c1, c2, c3] = *head;
    let len = u32::from_le_bytes([l0, l1, l2, l3]);
    let stored = u32::from_le_bytes([c0, c1, c2, c3]);
    if len as usize > MAX_PAYLOAD {
        return Next::Bad(CutReason::Oversized { len });
    }
    let Some(payload) = body.get(..len as usize) else {
        return Next::Bad(CutReason::TornPayload {
            len,
            have: body.len(),
        });
    };
    let computed = crc32fast::hash(payload);
    if computed != stored {
        return Next::Bad(CutReason::Checksum { stored, computed });
    }
    Next::Frame {
        payload,
        end: at + FRAME_HEADER + len as usize,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_read_back_and_every_truncation_is_torn() {
        let mut log = frame(b"hello");
        log.extend(frame(b""));
        log.extend(frame(b"world!"));
        let mut at = 0;
        let mut got = Vec::new();
        while let Next::Frame { payload, end } = next(&log, at) {
            got.push(payload.to_vec());
            at = end;
        }
        assert_eq!(at, log.len());
        assert_eq!(got, [b"hello".to_vec(), vec![], b"world!".to_vec()]);
        let last = log.len() - frame(b"world!").len();
        for cut in last + 1..log.len() {
            assert!(
                matches!(
                    next(&log[..cut], last),
                    Next::Bad(CutReason::TornFrameHeader { .. } | CutReason::TornPayload { .. })
                ),
                "cut at {cut}"
            );
        }
    }

    #[test]
    fn a_flipped_bit_fails_the_checksum() {
        let mut log = frame(b"hello");
        log[FRAME_HEADER + 2] ^= 0x10;
        assert!(matches!(
            next(&log, 0),
            Next::Bad(CutReason::Checksum { .. })
        ));
        let mut huge = frame(b"x");
        huge[..4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            next(&huge, 0),
            Next::Bad(CutReason::Oversized { .. })
        ));
    }
}
