mod env;
mod teacher_stage;
