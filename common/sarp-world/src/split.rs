//! The fixed train/eval split of floor plans: per room type, 5 floor plans are held out for
//! evaluation (the paper's "five environments from each of the four types") and the other 25 are
//! training floor plans, the only ones the dataset `D` and the detector rates are built from.
//!
//! The held-out five of a room type are the first five of its 30 floor plans (in numeric order)
//! after a ChaCha8 shuffle seeded with [`SPLIT_SEED`] plus the room type's index, sorted again.
//! That gives (pinned by the test `the_split_is_pinned`, so it can never change silently):
//!
//! * kitchen: FloorPlan3, 17, 18, 20, 23
//! * living room: FloorPlan212, 214, 215, 221, 225
//! * bedroom: FloorPlan301, 302, 306, 317, 324
//! * bathroom: FloorPlan401, 418, 426, 428, 430
//!
//! The list is the contract; the shuffle only records how it was chosen.

use crate::layout::{FloorPlan, Layouts, RoomType};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub const SPLIT_SEED: u64 = 2022;
pub const EVAL_PER_ROOM_TYPE: usize = 5;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Split {
    Train,
    Eval,
}

/// The iTHOR numbering: room type by block of 30.
pub fn room_type_of_number(n: u32) -> Option<RoomType> {
    match n {
        1..=30 => Some(RoomType::Kitchen),
        201..=230 => Some(RoomType::LivingRoom),
        301..=330 => Some(RoomType::Bedroom),
        401..=430 => Some(RoomType::Bathroom),
        _ => None,
    }
}

fn block_start(rt: RoomType) -> u32 {
    match rt {
        RoomType::Kitchen => 1,
        RoomType::LivingRoom => 201,
        RoomType::Bedroom => 301,
        RoomType::Bathroom => 401,
    }
}

/// The 20 evaluation floor plan numbers, by room type then number.
pub fn eval_floor_plan_numbers() -> Vec<u32> {
    let mut out = Vec::new();
    for (k, rt) in RoomType::ALL.into_iter().enumerate() {
        let start = block_start(rt);
        let mut nums: Vec<u32> = (start..start + 30).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(SPLIT_SEED + k as u64);
        nums.shuffle(&mut rng);
        let mut held: Vec<u32> = nums[..EVAL_PER_ROOM_TYPE].to_vec();
        held.sort_unstable();
        out.extend(held);
    }
    out
}

/// The 20 evaluation floor plan names (`FloorPlanN`), by room type then number.
pub fn eval_floor_plans() -> Vec<String> {
    eval_floor_plan_numbers()
        .into_iter()
        .map(|n| format!("FloorPlan{n}"))
        .collect()
}

/// The split of a floor plan; `None` for a name outside the iTHOR numbering.
pub fn split_of(floor_plan: &str) -> Option<Split> {
    let n: u32 = floor_plan.strip_prefix("FloorPlan")?.parse().ok()?;
    room_type_of_number(n)?;
    Some(if eval_floor_plan_numbers().contains(&n) {
        Split::Eval
    } else {
        Split::Train
    })
}

/// The loaded floor plans of one split, in numeric order.
pub fn floor_plans_of(layouts: &Layouts, split: Split) -> Vec<&FloorPlan> {
    let eval = eval_floor_plan_numbers();
    layouts
        .iter()
        .filter(|p| (eval.contains(&p.number)) == (split == Split::Eval))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_split_is_pinned() {
        assert_eq!(
            eval_floor_plan_numbers(),
            [
                3, 17, 18, 20, 23, 212, 214, 215, 221, 225, 301, 302, 306, 317, 324, 401, 418, 426,
                428, 430
            ]
        );
        assert_eq!(split_of("FloorPlan3"), Some(Split::Eval));
        assert_eq!(split_of("FloorPlan4"), Some(Split::Train));
        assert_eq!(split_of("FloorPlan31"), None);
        assert_eq!(split_of("Kitchen"), None);
    }
}
