mod checkpoints;
mod env;
mod env_state;
mod risk_eval;
mod student_stages;
mod teacher_stage;
