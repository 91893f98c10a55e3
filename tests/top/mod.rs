mod checkpoints;
mod env;
mod env_state;
mod fixtures;
mod risk_eval;
mod scenarios;
mod student_stages;
mod teacher_stage;
