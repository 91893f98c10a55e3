//! Tiny configs shared by the stage tests.

use wary::stages::teacher::TeacherStage;
use wary_policy::StudentConfig;

/// A one-iteration teacher stage on `super::env::tiny_task` with `steps` steps per env.
pub fn tiny_teacher_stage(steps: usize) -> TeacherStage {
    let mut t = TeacherStage {
        iterations: 1,
        task: super::env::tiny_task(),
        ..TeacherStage::default()
    };
    t.runner.num_steps_per_env = steps;
    t.runner.empirical_normalization = true;
    t.ppo.num_mini_batches = 1;
    t.ppo.num_learning_epochs = 1;
    t.teacher.actor_hidden = vec![8];
    t.teacher.critic_hidden = vec![8];
    t
}

/// A student with every width cut to a few units (2 members × 2 passes).
pub fn tiny_student(variance_input: bool) -> StudentConfig {
    StudentConfig {
        extero_hidden: vec![8],
        extero_out: 6,
        members: 2,
        dropout_passes: 2,
        gru_hidden: 8,
        belief_hidden: 8,
        decoder_hidden: 8,
        action_hidden: vec![8],
        variance_input,
        ..StudentConfig::default()
    }
}
