//! The attachment rmw_zenoh requires on every sample (samples without one are dropped):
//! `zenoh_ext` serialization of `(i64 sequence number, i64 source timestamp in ns since the
//! UNIX epoch, [u8; 16] GID)`, 33 bytes: two little-endian i64, the LEB128 length byte 0x10,
//! the 16 GID bytes. This is the layout of rmw_zenoh 0.6 (Kilted, Rolling) and 0.2.4 (Jazzy).

use thiserror::Error;

/// The attachment's size on the wire.
pub const LEN: usize = 33;

/// A sample's attachment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    /// Counts per publisher from 1.
    pub sequence: i64,
    /// When the publisher sent it, ns since the UNIX epoch.
    pub source_timestamp_ns: i64,
    /// The publisher's id; rmw_zenoh hashes the entity's liveliness token, receivers only
    /// compare it.
    pub gid: [u8; 16],
}

/// Why bytes are not an attachment.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum AttachmentError {
    #[error(
        "attachment of {0} bytes: rmw_zenoh's is 33 (i64 sequence, i64 timestamp, 16-byte gid)"
    )]
    Length(usize),
    #[error("attachment gid length byte is {0:#04x}, not 0x10 (an older rmw_zenoh layout?)")]
    GidLength(u8),
    #[error("attachment sequence number {0} is below 1")]
    Sequence(i64),
}

impl Attachment {
    /// The 33 bytes.
    pub fn encode(&self) -> [u8; LEN] {
        let mut b = [0u8; LEN];
        b[..8].copy_from_slice(&self.sequence.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        b[16] = 16;
        b[17..].copy_from_slice(&self.gid);
        b
    }

    /// The attachment in `bytes`, or why not.
    pub fn decode(bytes: &[u8]) -> Result<Attachment, AttachmentError> {
        let b: &[u8; LEN] = bytes
            .try_into()
            .map_err(|_| AttachmentError::Length(bytes.len()))?;
        if b[16] != 16 {
            return Err(AttachmentError::GidLength(b[16]));
        }
        let sequence = i64::from_le_bytes(b[..8].try_into().expect("8 bytes"));
        if sequence < 1 {
            return Err(AttachmentError::Sequence(sequence));
        }
        Ok(Attachment {
            sequence,
            source_timestamp_ns: i64::from_le_bytes(b[8..16].try_into().expect("8 bytes")),
            gid: b[17..].try_into().expect("16 bytes"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_is_two_i64_a_length_byte_and_sixteen_bytes() {
        let a = Attachment {
            sequence: 1,
            source_timestamp_ns: 0x0102_0304_0506_0708,
            gid: [0xAA; 16],
        };
        let b = a.encode();
        assert_eq!(&b[..8], [1, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(&b[8..16], [8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(b[16], 0x10);
        assert_eq!(&b[17..], [0xAA; 16]);
        assert_eq!(Attachment::decode(&b), Ok(a));
    }

    #[test]
    fn short_long_and_old_layouts_are_refused() {
        let b = Attachment {
            sequence: 3,
            source_timestamp_ns: 5,
            gid: [1; 16],
        }
        .encode();
        assert_eq!(
            Attachment::decode(&b[..32]),
            Err(AttachmentError::Length(32))
        );
        assert_eq!(Attachment::decode(&[]), Err(AttachmentError::Length(0)));
        let mut long = b.to_vec();
        long.push(0);
        assert_eq!(Attachment::decode(&long), Err(AttachmentError::Length(34)));
        let mut bad = b;
        bad[16] = 0x20;
        assert_eq!(
            Attachment::decode(&bad),
            Err(AttachmentError::GidLength(0x20))
        );
        let mut zero = b;
        zero[..8].copy_from_slice(&0i64.to_le_bytes());
        assert_eq!(Attachment::decode(&zero), Err(AttachmentError::Sequence(0)));
    }
}
