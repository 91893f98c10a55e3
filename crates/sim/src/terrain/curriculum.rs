//! legged_gym's terrain curriculum, as plain functions any task can call.

use rand::{Rng, RngExt};

/// Difficulty of `level` among `levels`: `level / (levels − 1)`, so the last level is `d = 1`
/// (a single level has `d = 0`).
///
/// # Panics
/// If `level >= levels`.
#[track_caller]
pub fn difficulty(level: usize, levels: usize) -> f32 {
    assert!(level < levels, "difficulty: level {level} of {levels}");
    if levels == 1 {
        0.0
    } else {
        level as f32 / (levels - 1) as f32
    }
}

/// The level for the next episode (legged_gym `_update_terrain_curriculum`).
///
/// - up one level when the robot `walked` (distance from its spawn point, m) more than half a tile;
/// - otherwise down one level when it walked less than half the `commanded` distance
///   (`|command_xy| · episode_length_s`);
/// - a robot that climbs past the last level is sent to a uniformly random level (so the hardest tiles do
///   not collect every robot), and the level never drops below 0.
///
/// # Panics
/// If `level >= levels`.
#[track_caller]
pub fn next_level<R: Rng + ?Sized>(
    level: usize,
    levels: usize,
    walked: f32,
    commanded: f32,
    tile_size: f32,
    rng: &mut R,
) -> usize {
    assert!(level < levels, "next_level: level {level} of {levels}");
    let up = walked > 0.5 * tile_size;
    let down = !up && walked < 0.5 * commanded;
    if up {
        if level + 1 >= levels {
            rng.random_range(0..levels)
        } else {
            level + 1
        }
    } else if down {
        level.saturating_sub(1)
    } else {
        level
    }
}

/// The level for the next episode on a non-traversable tile (pits, walls; ours).
///
/// legged_gym's distance rule ([`next_level`]) demotes a robot that stops, which on these tiles is
/// the behaviour we want. Here a robot that `survived` its episode (reached the time-out without a
/// termination) goes up one level and a robot whose episode terminated (fell into a pit, hit a wall)
/// goes down one; past the last level it is sent to a uniformly random level, as in [`next_level`].
///
/// # Panics
/// If `level >= levels`.
#[track_caller]
pub fn next_level_by_survival<R: Rng + ?Sized>(
    level: usize,
    levels: usize,
    survived: bool,
    rng: &mut R,
) -> usize {
    assert!(
        level < levels,
        "next_level_by_survival: level {level} of {levels}"
    );
    if !survived {
        level.saturating_sub(1)
    } else if level + 1 >= levels {
        rng.random_range(0..levels)
    } else {
        level + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn level_rule_matches_legged_gym() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        // Walked 4.1 m of an 8 m tile: up.
        assert_eq!(next_level(3, 10, 4.1, 20.0, 8.0, &mut rng), 4);
        // Exactly half a tile is not "more than half".
        assert_eq!(next_level(3, 10, 4.0, 6.0, 8.0, &mut rng), 3);
        // Walked 2 m of a commanded 10 m: down; at level 0 it stays.
        assert_eq!(next_level(3, 10, 2.0, 10.0, 8.0, &mut rng), 2);
        assert_eq!(next_level(0, 10, 2.0, 10.0, 8.0, &mut rng), 0);
        // Walked more than half the command but less than half a tile: stays.
        assert_eq!(next_level(3, 10, 3.0, 5.0, 8.0, &mut rng), 3);
        // Solving the last level sends the robot to a random level; over many draws all appear.
        let mut seen = [false; 10];
        for _ in 0..500 {
            seen[next_level(9, 10, 5.0, 0.0, 8.0, &mut rng)] = true;
        }
        assert!(seen.iter().all(|&s| s), "{seen:?}");
    }

    #[test]
    fn survival_rule_promotes_survivors_and_demotes_falls() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert_eq!(next_level_by_survival(3, 10, true, &mut rng), 4);
        assert_eq!(next_level_by_survival(3, 10, false, &mut rng), 2);
        assert_eq!(next_level_by_survival(0, 10, false, &mut rng), 0);
        let mut seen = [false; 10];
        for _ in 0..500 {
            seen[next_level_by_survival(9, 10, true, &mut rng)] = true;
        }
        assert!(seen.iter().all(|&s| s), "{seen:?}");
    }

    #[test]
    fn difficulty_spans_zero_to_one() {
        assert_eq!(difficulty(0, 10), 0.0);
        assert_eq!(difficulty(9, 10), 1.0);
        assert!((difficulty(3, 7) - 0.5).abs() < 1e-7);
        assert_eq!(difficulty(0, 1), 0.0);
    }
}
