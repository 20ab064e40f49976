//! Seed streams. Every random thing has its own stream, derived from the trial's seed and
//! *what* it is: the `k`-th image taken at waypoint `w` uses `(seed, IMAGE, w, k)`, the `i`-th
//! `go` `(seed, MOVE, i)`. Two methods whose robot stands at the same waypoint for the same
//! time see the same image, whatever they did in between.

/// Stream of the trial draw (placement, target, start).
pub const STREAM_SAMPLE: u64 = 1;
/// Stream of the trial's own seed.
pub const STREAM_TRIAL: u64 = 2;
/// Stream of a robot's images.
pub const STREAM_IMAGE: u64 = 3;
/// Stream of a robot's moves.
pub const STREAM_MOVE: u64 = 4;
/// Stream of the other robots' seeds in a task.
pub const STREAM_ROBOT: u64 = 0x0052_4F42_4F54;

/// splitmix64-style mixing of a seed with parts, so every random thing has its own stream.
pub fn mix_seed(base: u64, parts: &[u64]) -> u64 {
    let mut s = base ^ 0x5A52_5045_5641_4C00;
    for &p in parts {
        s ^= p;
        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        s = z ^ (z >> 31);
    }
    s
}

/// A robot's seed in a task: the task seed for the first robot (so a one-robot search sees
/// the images of the library trial with that seed), a derived one for the others.
pub fn robot_seed(task_seed: u64, index: usize) -> u64 {
    if index == 0 {
        task_seed
    } else {
        mix_seed(task_seed, &[STREAM_ROBOT, index as u64])
    }
}

/// A floor plan's number (`FloorPlan212` is 212), else a hash of its name.
pub fn plan_number(name: &str) -> u64 {
    name.strip_prefix("FloorPlan")
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| {
            name.bytes()
                .fold(0u64, |h, b| h.wrapping_mul(131) ^ u64::from(b))
        })
}
