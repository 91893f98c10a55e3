mod checkpoints;
mod env;
mod env_state;
mod fixtures;
mod risk_eval;
mod student_stages;
mod teacher_stage;
