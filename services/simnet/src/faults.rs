//! Which faults a run may inject, and the plan of them one seed draws.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::time::Duration;

/// The kinds of fault a run may inject (`--faults delay,duplicate,...`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultKinds {
    /// Per-message link delays (0-40 ms) instead of a fixed 1 ms: messages on different keys
    /// overtake each other; on one key from one sender they stay in order, as on a Zenoh link.
    pub delay: bool,
    /// A message delivered twice (a retransmission after a reconnect).
    pub duplicate: bool,
    /// A robot, or the operator's client (`sarp task`), cut off for a while (its link down both
    /// ways, its liveliness token gone): what is sent meanwhile is lost, as Zenoh loses puts
    /// while a router is down.
    pub partition: bool,
    /// A robot that dies: it stops, its token goes and never comes back.
    pub robot_death: bool,
    /// The policy killed at any point and restarted, keeping only its task journals.
    pub policy_restart: bool,
    /// Graph fusion killed at any point and restarted from its state directory (what reaches
    /// it meanwhile is lost).
    pub fusion_restart: bool,
    /// A process's monotonic clock jumps forward (a paused VM or process resumed): its timers
    /// come due at once. A restarted process's clock starts again at zero in any run.
    pub clock_jump: bool,
}

impl FaultKinds {
    pub const NAMES: [&'static str; 7] = [
        "delay",
        "duplicate",
        "partition",
        "robot-death",
        "policy-restart",
        "fusion-restart",
        "clock-jump",
    ];

    /// Every kind.
    pub fn all() -> Self {
        Self {
            delay: true,
            duplicate: true,
            partition: true,
            robot_death: true,
            policy_restart: true,
            fusion_restart: true,
            clock_jump: true,
        }
    }

    pub fn any(&self) -> bool {
        *self != Self::default()
    }

    /// Whether these faults lose nothing for good: a message is late, comes twice, or (the
    /// policy's restart) is lost while the robustness rules make it good again (a resent
    /// command, a repeated assignment, the journal). Then every decision must be what it is
    /// without faults. Partitions, deaths, fusion's restarts and clock jumps can change them
    /// (a robot lost, a local graph missing, a timeout come early).
    pub fn lose_nothing(&self) -> bool {
        !(self.partition || self.robot_death || self.fusion_restart || self.clock_jump)
    }
}

/// A fault list that names a kind there is not.
#[derive(Debug, thiserror::Error)]
#[error("unknown fault {0:?}: expected none, all or a comma list of delay, duplicate, partition, robot-death, policy-restart, fusion-restart, clock-jump")]
pub struct UnknownFault(pub String);

impl std::str::FromStr for FaultKinds {
    type Err = UnknownFault;
    fn from_str(s: &str) -> Result<Self, UnknownFault> {
        match s {
            "none" | "" => return Ok(Self::default()),
            "all" => return Ok(Self::all()),
            _ => {}
        }
        let mut k = Self::default();
        for name in s.split(',').map(str::trim) {
            match name {
                "delay" => k.delay = true,
                "duplicate" => k.duplicate = true,
                "partition" => k.partition = true,
                "robot-death" => k.robot_death = true,
                "policy-restart" => k.policy_restart = true,
                "fusion-restart" => k.fusion_restart = true,
                "clock-jump" => k.clock_jump = true,
                other => return Err(UnknownFault(other.to_owned())),
            }
        }
        Ok(k)
    }
}

/// A robot's link down from `from` for `length`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Partition {
    pub robot: usize,
    pub from: Duration,
    pub length: Duration,
}

/// A process of the deployment whose clock may jump.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Process {
    Policy,
    Inference,
    GraphFusion,
    Robot(usize),
}

/// `process`'s clock jumps forward by `by` at `at`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockJump {
    pub process: Process,
    pub at: Duration,
    pub by: Duration,
}

/// The faults of one run, drawn from its seed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultPlan {
    /// The largest link delay (ms); 0: every message takes 1 ms.
    pub max_delay_ms: u64,
    /// The chance that a message is delivered twice.
    pub duplicate_p: f64,
    pub partitions: Vec<Partition>,
    /// Robots that die, and when.
    pub deaths: Vec<(usize, Duration)>,
    /// When the policy is killed, and how long it stays down.
    pub policy_kills: Vec<(Duration, Duration)>,
    /// When graph fusion is killed, and how long it stays down.
    pub fusion_kills: Vec<(Duration, Duration)>,
    pub clock_jumps: Vec<ClockJump>,
    /// When the operator's client is cut off, and for how long.
    pub operator_cuts: Vec<(Duration, Duration)>,
}

fn ms(rng: &mut ChaCha8Rng, lo: u64, hi: u64) -> Duration {
    Duration::from_millis(rng.gen_range(lo..=hi))
}

impl FaultPlan {
    /// The plan of a run with `robots` robots: each kind in `kinds` is drawn, so that most
    /// runs hold some of each and many hold none of a kind.
    pub fn draw(kinds: FaultKinds, robots: usize, rng: &mut ChaCha8Rng) -> Self {
        let mut plan = Self::default();
        if kinds.delay {
            plan.max_delay_ms = rng.gen_range(2..=40);
        }
        if kinds.duplicate {
            plan.duplicate_p = rng.gen_range(0.0..0.1);
        }
        if kinds.partition {
            for _ in 0..rng.gen_range(0..=2) {
                plan.partitions.push(Partition {
                    robot: rng.gen_range(0..robots),
                    from: ms(rng, 0, 8_000),
                    // Shorter and longer than the policy's lost-robot grace (5 s).
                    length: ms(rng, 100, 7_000),
                });
            }
        }
        if kinds.robot_death && rng.gen_bool(0.4) {
            plan.deaths
                .push((rng.gen_range(0..robots), ms(rng, 0, 10_000)));
        }
        if kinds.policy_restart {
            for _ in 0..rng.gen_range(0..=2) {
                plan.policy_kills
                    .push((ms(rng, 0, 8_000), ms(rng, 50, 3_000)));
            }
        }
        // Drawn after the kinds above, so that their plans stay what they were for a seed.
        if kinds.fusion_restart {
            for _ in 0..rng.gen_range(0..=2) {
                plan.fusion_kills
                    .push((ms(rng, 0, 8_000), ms(rng, 50, 3_000)));
            }
        }
        if kinds.clock_jump {
            for _ in 0..rng.gen_range(0..=2) {
                let process = match rng.gen_range(0..3 + robots) {
                    0 => Process::Policy,
                    1 => Process::Inference,
                    2 => Process::GraphFusion,
                    r => Process::Robot(r - 3),
                };
                // Shorter and longer than the policy's waits (the lost-robot grace, 5 s; an
                // observation, 20 s).
                let (at, by) = (ms(rng, 0, 8_000), ms(rng, 10, 30_000));
                plan.clock_jumps.push(ClockJump { process, at, by });
            }
        }
        if kinds.partition && rng.gen_bool(0.5) {
            // Long enough, at times, to miss the task's end and assign it again on its way back.
            plan.operator_cuts
                .push((ms(rng, 0, 8_000), ms(rng, 100, 15_000)));
        }
        plan
    }
}
