mod env;
mod env_state;
mod teacher_stage;
