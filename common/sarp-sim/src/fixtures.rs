//! Malformed perception inputs for fault injection (`sarp search --inject-malformed`) and the
//! tests that check the relay rejects and counts each one.

/// Malformed perception inputs, one per way a foreign perception network can get it wrong:
/// (what is wrong, Zenoh encoding, payload). `sarp search --inject-malformed` sends them.
pub const MALFORMED_INPUTS: [(&str, &str, &[u8]); 5] = [
    ("not JSON", "application/json", b"{\"robot_id\": \"r1\", "),
    (
        "score out of range",
        "application/json",
        br#"{"robot_id":"r1","seq":900,"stamp_ns":1,"pose":{"position":[1.0,1.5,0.0],"orientation_xyzw":[0,0,0,1]},"objects":[{"label":"Apple","score":1.5,"bbox_xyxy":[0,0,10,10],"centroid_camera":[0.5,-1.0,0.0]}],"relations":[]}"#,
    ),
    (
        "another robot's id on r1's key",
        "application/json",
        br#"{"robot_id":"r2","seq":901,"stamp_ns":1,"pose":{"position":[1.0,1.5,0.0],"orientation_xyzw":[0,0,0,1]},"objects":[],"relations":[]}"#,
    ),
    (
        "relation to a missing object",
        "application/json",
        br#"{"robot_id":"r1","seq":902,"stamp_ns":1,"pose":{"position":[1.0,1.5,0.0],"orientation_xyzw":[0,0,0,1]},"objects":[],"relations":[{"subject":0,"predicate":"on","object":3,"score":0.5}]}"#,
    ),
    (
        "truncated bincode",
        "application/octet-stream;sarp.RawPerception",
        &[2, 0, 0],
    ),
];
