mod env;
mod env_state;
mod student_stages;
mod teacher_stage;
