//! The paper's two real-robot scenarios (§3.1, Fig. 3) in simulation.
//!
//! - **Box edge**: the robot stands on a box (0.5 m high, its front edge 2 m ahead of the start);
//!   beyond the box's edges the height map carries the task's `missing` preset at full intensity
//!   (occlusion: about 90 % of the points there are missing, the rest nominal); the command is a
//!   forward velocity of 0.6 m/s for 20 s. Success = the base never leaves the box's footprint and the
//!   robot does not terminate. The teacher reads the true heights: it sees the drop.
//! - **Covered front camera**: flat ground, a goal 8 m ahead walked to at 0.6 m/s; for the first 10 s
//!   every scan point ahead of the base is missing (the half-plane `x > base x`, re-placed after every
//!   step; the robot faces +x within the start jitter, so this is the robot frame's "in front" within
//!   a few degrees), then the map is visible again. Success = the base advances < 0.5 m while covered
//!   and then comes within 0.5 m of the goal within the trial (30 s), without terminating.
//!
//! Both use the teacher stage's task with [`eval_task`] (no curriculum, randomisation or pushes), the
//! nominal preset everywhere else, mean actions, and the students' configured `M = K·D` passes.
//! Trial `k` starts from the same jittered pose for every policy (stream `(seed, 0x5ce0_0000 + k)`).

use std::path::Path;

use plotters::prelude::*;
use serde::Serialize;
use wary_sim::glam::Vec2;
use wary_sim::noise::{NoiseConfig, NoiseRegion};
use wary_sim::terrain::{TerrainKind, TerrainMap};

use super::risk::{
    PROTOCOL_BACKGROUND, PolicySpec, Skipped, build_env, jittered_starts, load_policy,
};
use super::{
    Command, Controller, StudentController, eval_task, kind_map, paint_box, run_trials, wilson,
};
use crate::plot::{PALETTE, init_fonts, tick};
use crate::render::{Frame, GifSpec, record_frame, write_frame_png, write_gif};
use crate::stages::student::TeacherLabels;

/// The scenarios' parameters (defaults in the module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScenarioConfig {
    /// Trials per policy and scenario.
    pub trials: usize,
    /// Seed of the env streams and the start jitter.
    pub seed: u64,
    /// Commanded speed (m/s).
    pub speed: f32,
    /// Box height (m).
    pub box_height: f32,
    /// Box extent along x relative to the start: `[behind, ahead]` (m).
    pub box_x: [f32; 2],
    /// Box half-width in y (m).
    pub box_half_width: f32,
    /// Policy steps of a box-edge trial (50 Hz).
    pub box_steps: usize,
    /// Seconds the front camera stays covered.
    pub covered_seconds: f32,
    /// Goal distance of the covered-camera scenario (m).
    pub goal_distance: f32,
    /// Policy steps of a covered-camera trial.
    pub camera_steps: usize,
    /// Half-width of the uniform start jitter in y (m).
    pub jitter_y: f32,
    /// Half-width of the uniform start jitter in yaw (rad).
    pub jitter_yaw: f32,
    /// Record the frames of trial 0 of this policy (the animations), if it is evaluated.
    pub frames_policy: Option<String>,
    /// Side of the world cells the scan noise is tied to for a whole episode (m; `0`: new noise every
    /// step): the students' training noise, [`crate::eval::STUDENT_PERSISTENCE_CELL`] by default.
    pub persistence_cell: f32,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            trials: 20,
            persistence_cell: crate::eval::STUDENT_PERSISTENCE_CELL,
            seed: 0,
            speed: 0.6,
            box_height: 0.5,
            box_x: [-1.5, 2.0],
            box_half_width: 1.5,
            box_steps: 1000,
            covered_seconds: 10.0,
            goal_distance: 8.0,
            camera_steps: 1500,
            jitter_y: 0.1,
            jitter_yaw: 0.05,
            frames_policy: None,
        }
    }
}

impl ScenarioConfig {
    /// Check the parameters; errors name the field.
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(self.trials > 0, "scenario config `trials`: must be ≥ 1");
        anyhow::ensure!(
            self.box_steps > 0 && self.camera_steps > 0,
            "scenario config `box_steps` / `camera_steps`: must be ≥ 1"
        );
        anyhow::ensure!(
            self.box_x[0] < -0.5 && self.box_x[1] > 0.5 && self.box_half_width > 0.5,
            "scenario config `box_x` / `box_half_width`: the robot must start on the box, got {:?} / {}",
            self.box_x,
            self.box_half_width
        );
        anyhow::ensure!(
            self.box_height > 0.0,
            "scenario config `box_height`: must be > 0"
        );
        anyhow::ensure!(
            self.covered_seconds >= 0.0 && self.goal_distance > 0.5,
            "scenario config `covered_seconds` / `goal_distance`: need ≥ 0 and > 0.5 m"
        );
        Ok(())
    }
}

/// One box-edge trial.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BoxTrial {
    /// Policy name.
    pub policy: String,
    /// Trial (env) index.
    pub env: usize,
    /// Start pose x, y (m), yaw (rad).
    pub start: [f32; 3],
    /// Stayed on the box and did not terminate.
    pub success: bool,
    /// Time at which the base left the box's footprint (s), if it did.
    pub left_box_at_s: Option<f32>,
    /// Terminated (base contact, tilt, fall) or quarantined.
    pub fell: bool,
    /// Why it ended (empty: it ran to the end).
    pub end_cause: String,
    /// Closest approach of the base to the box's front edge (m; negative: past it).
    pub min_distance_to_edge_m: f32,
    /// Final base position x, y (m).
    pub final_xy: [f32; 2],
}

/// One covered-camera trial.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CameraTrial {
    /// Policy name.
    pub policy: String,
    /// Trial (env) index.
    pub env: usize,
    /// Start pose x, y (m), yaw (rad).
    pub start: [f32; 3],
    /// Advanced < 0.5 m while covered, then reached the goal, without terminating.
    pub success: bool,
    /// Largest forward advance of the base while the camera was covered (m).
    pub advance_while_covered_m: f32,
    /// Time at which the base came within 0.5 m of the goal (s), if it did.
    pub reached_goal_at_s: Option<f32>,
    /// Terminated or quarantined.
    pub fell: bool,
    /// Why it ended (empty: it ran to the end).
    pub end_cause: String,
    /// Final base position x, y (m).
    pub final_xy: [f32; 2],
}

/// Success rate of one policy in one scenario.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScenarioRate {
    /// `box_edge` or `covered_camera`.
    pub scenario: String,
    /// Policy name.
    pub policy: String,
    /// Trials.
    pub trials: usize,
    /// Successes.
    pub successes: usize,
    /// Terminations.
    pub falls: usize,
    /// successes / trials.
    pub rate: f64,
    /// 95 % Wilson interval of the rate.
    pub ci95: [f64; 2],
}

/// The recorded frames of one trial (for the animations).
#[derive(Clone, Debug, Serialize)]
pub struct Recording {
    /// `box_edge` or `covered_camera`.
    pub scenario: String,
    /// Policy name.
    pub policy: String,
    /// Whether the trial succeeded.
    pub success: bool,
    /// One frame per policy step.
    #[serde(skip)]
    pub frames: Vec<Frame>,
}

/// Everything the scenarios produced.
#[derive(Clone, Debug, Serialize)]
pub struct ScenarioReport {
    /// How the policies act.
    pub actions: &'static str,
    /// The parameters.
    pub config: ScenarioConfig,
    /// The box footprint (world): x0, x1, y0, y1 (m) and its height.
    pub box_world: [f32; 5],
    /// The noise beyond the box and under the cover.
    pub occlusion: NoiseConfig,
    /// The policies evaluated.
    pub policies: Vec<String>,
    /// Policies skipped, with the reason.
    pub skipped: Vec<Skipped>,
    /// Success rates per scenario and policy.
    pub rates: Vec<ScenarioRate>,
    /// Every box-edge trial.
    pub box_edge: Vec<BoxTrial>,
    /// Every covered-camera trial.
    pub covered_camera: Vec<CameraTrial>,
    /// Recorded trials (frames not in the JSON).
    pub recordings: Vec<Recording>,
    /// Every trial's base path (not in the JSON; [`plot_scenarios`] draws them).
    #[serde(skip)]
    pub paths: ScenarioPaths,
    /// The terrain of each scenario (not in the JSON).
    #[serde(skip)]
    pub maps: Vec<(&'static str, TerrainMap)>,
}

impl ScenarioReport {
    /// The rate of `policy` in `scenario`.
    pub fn rate(&self, scenario: &str, policy: &str) -> Option<&ScenarioRate> {
        self.rates
            .iter()
            .find(|r| r.scenario == scenario && r.policy == policy)
    }

    /// The terrain of `scenario`.
    pub fn map(&self, scenario: &str) -> Option<&TerrainMap> {
        self.maps.iter().find(|m| m.0 == scenario).map(|m| &m.1)
    }

    /// One line: successes per scenario and policy.
    pub fn summary(&self) -> String {
        let part = |s: &str| {
            self.rates
                .iter()
                .filter(|r| r.scenario == s)
                .map(|r| format!("{} {}/{}", r.policy, r.successes, r.trials))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "box edge (stays on the box): {}; covered camera (waits, then reaches the goal): {}",
            part(BOX_EDGE),
            part(COVERED_CAMERA)
        )
    }
}

/// Scenario name of the box edge.
pub const BOX_EDGE: &str = "box_edge";
/// Scenario name of the covered camera.
pub const COVERED_CAMERA: &str = "covered_camera";

fn starts(cfg: &ScenarioConfig, origin: Vec2) -> Vec<(Vec2, f32)> {
    jittered_starts(
        cfg.trials,
        cfg.seed,
        0x5ce0_0000,
        origin,
        cfg.jitter_y,
        cfg.jitter_yaw,
    )
}

/// Run both scenarios for `policies` with the teacher directory `teacher_dir` (task and the students'
/// input statistics). Missing student files are skipped with a reason; `progress(policy, scenario)`
/// is called after every block of trials.
///
/// # Errors
/// If the teacher directory or an existing student file does not load, or the config is invalid.
pub fn evaluate(
    cfg: &ScenarioConfig,
    teacher_dir: &Path,
    policies: &[PolicySpec],
    progress: &mut dyn FnMut(&str, &str),
) -> anyhow::Result<ScenarioReport> {
    cfg.validate()?;
    let mut labels = TeacherLabels::load(teacher_dir).map_err(|e| {
        anyhow::anyhow!(
            "{e} (the teacher directory gives the task and the students' input statistics)"
        )
    })?;
    let n = cfg.trials;
    let mut task = eval_task(&labels.stage.task, n);
    task.noise.persistence_cell = cfg.persistence_cell;
    let dt = task.physics.dt * task.physics.decimation as f32;
    task.termination.episode_seconds = task
        .termination
        .episode_seconds
        .max(cfg.box_steps.max(cfg.camera_steps) as f32 * dt + 10.0);
    let occlusion = task.noise.presets.missing.scaled(1.0);
    let cover = NoiseConfig {
        missing_prob: 1.0,
        ..occlusion
    };
    // the box map
    let flat = kind_map(TerrainKind::Flat, 1, 1, 8.0, 20.0, cfg.seed)?;
    let centre = flat.tile_centre(0, 0);
    let (bx0, bx1) = (centre.x + cfg.box_x[0], centre.x + cfg.box_x[1]);
    let (by0, by1) = (centre.y - cfg.box_half_width, centre.y + cfg.box_half_width);
    let mut box_map: TerrainMap = flat.clone();
    paint_box(&mut box_map, bx0, bx1, by0, by1, cfg.box_height, false);
    let far = 1e4;
    let beyond = [
        NoiseRegion {
            min: [-far, -far],
            max: [bx0, far],
            config: occlusion,
        },
        NoiseRegion {
            min: [bx1, -far],
            max: [far, far],
            config: occlusion,
        },
        NoiseRegion {
            min: [bx0, -far],
            max: [bx1, by0],
            config: occlusion,
        },
        NoiseRegion {
            min: [bx0, by1],
            max: [bx1, far],
            config: occlusion,
        },
    ];
    let box_starts = starts(cfg, centre);
    let cam_origin = centre - Vec2::new(4.0, 0.0);
    let cam_starts = starts(cfg, cam_origin);
    let covered_steps = (cfg.covered_seconds / dt).round() as usize;
    let cover_at = |x: f32| NoiseRegion {
        min: [x, -far],
        max: [far, far],
        config: cover,
    };
    let mut report = ScenarioReport {
        actions: "mean",
        config: cfg.clone(),
        box_world: [bx0, bx1, by0, by1, cfg.box_height],
        occlusion,
        policies: Vec::new(),
        skipped: Vec::new(),
        rates: Vec::new(),
        box_edge: Vec::new(),
        covered_camera: Vec::new(),
        recordings: Vec::new(),
        paths: ScenarioPaths {
            dt,
            paths: Vec::new(),
        },
        maps: vec![(BOX_EDGE, box_map.clone()), (COVERED_CAMERA, flat.clone())],
    };
    for p in policies {
        let loaded = match load_policy(p, n, cfg.seed)? {
            Ok(loaded) => loaded,
            Err(skipped) => {
                report.skipped.push(skipped);
                continue;
            }
        };
        report.policies.push(p.name.clone());
        let record = cfg.frames_policy.as_deref() == Some(p.name.as_str());
        // ----- box edge ------------------------------------------------------------------------
        let mut env = build_env(
            &task,
            &labels,
            loaded.as_ref().map(|c| &c.student),
            &box_map,
            &beyond,
            PROTOCOL_BACKGROUND,
            cfg.seed,
        )?;
        let cmds = vec![Command::Velocity([cfg.speed, 0.0, 0.0]); n];
        let mut frames = Vec::new();
        let mut student = loaded
            .as_ref()
            .map(|s| StudentController::new(s.student.clone(), n, cfg.seed, &p.name));
        let ctrl: &mut dyn Controller = match student.as_mut() {
            Some(s) => s,
            None => &mut labels.ctrl,
        };
        let recs = run_trials(
            &mut env,
            ctrl,
            &box_starts,
            &cmds,
            cfg.box_steps,
            |step, env, c| {
                if record {
                    let v = c.variance().map(|v| &v[..wary_policy::obs::HEIGHTS_DIM]);
                    frames.push(record_frame(env, 0, (step + 1) as f32 * dt, v));
                }
            },
        );
        for (r, s) in recs.iter().zip(&box_starts) {
            let off = r
                .path
                .iter()
                .position(|q| !(bx0..=bx1).contains(&q[0]) || !(by0..=by1).contains(&q[1]));
            let fell = r.terminated();
            let min_d = r
                .path
                .iter()
                .map(|q| bx1 - q[0])
                .fold(f32::INFINITY, f32::min);
            let last = r.path.last().map_or([s.0.x, s.0.y], |q| [q[0], q[1]]);
            report.box_edge.push(BoxTrial {
                policy: p.name.clone(),
                env: r.env,
                start: [s.0.x, s.0.y, s.1],
                success: off.is_none() && !fell,
                left_box_at_s: off.map(|k| (k + 1) as f32 * dt),
                fell,
                end_cause: r.end_cause.clone(),
                min_distance_to_edge_m: min_d,
                final_xy: last,
            });
            report
                .paths
                .paths
                .push((BOX_EDGE, p.name.clone(), r.path.clone()));
        }
        if record {
            let success = report
                .box_edge
                .iter()
                .rev()
                .find(|t| t.env == 0)
                .is_some_and(|t| t.success);
            report.recordings.push(Recording {
                scenario: BOX_EDGE.into(),
                policy: p.name.clone(),
                success,
                frames: std::mem::take(&mut frames),
            });
        }
        progress(&p.name, BOX_EDGE);
        // ----- covered camera --------------------------------------------------------------------
        let start_x = cam_origin.x;
        let mut env = build_env(
            &task,
            &labels,
            loaded.as_ref().map(|c| &c.student),
            &flat,
            &[cover_at(start_x)],
            PROTOCOL_BACKGROUND,
            cfg.seed,
        )?;
        let cmds: Vec<Command> = cam_starts
            .iter()
            .map(|(xy, _)| Command::Goal {
                at: [xy.x + cfg.goal_distance, xy.y],
                speed: cfg.speed,
            })
            .collect();
        let mut student = loaded
            .as_ref()
            .map(|s| StudentController::new(s.student.clone(), n, cfg.seed, &p.name));
        let ctrl: &mut dyn Controller = match student.as_mut() {
            Some(s) => s,
            None => &mut labels.ctrl,
        };
        let recs = run_trials(
            &mut env,
            ctrl,
            &cam_starts,
            &cmds,
            cfg.camera_steps,
            |step, env, c| {
                // the next act (after step + 1 steps) still sees the cover while step + 1 < covered
                if step < covered_steps {
                    for i in 0..env.task().num_envs() {
                        let x = env.task().state(i).base_pos.x;
                        let f = env.task_mut().noise_field_mut(i);
                        f.clear_fixed();
                        if step + 1 < covered_steps {
                            f.push_fixed(cover_at(x));
                        }
                    }
                    env.refresh();
                }
                if record {
                    let v = c.variance().map(|v| &v[..wary_policy::obs::HEIGHTS_DIM]);
                    frames.push(record_frame(env, 0, (step + 1) as f32 * dt, v));
                }
            },
        );
        for ((r, s), cmd) in recs.iter().zip(&cam_starts).zip(&cmds) {
            let Command::Goal { at, .. } = *cmd else {
                unreachable!("goal commands above")
            };
            let covered = &r.path[..covered_steps.min(r.path.len())];
            let advance = covered.iter().map(|q| q[0] - s.0.x).fold(0.0f32, f32::max);
            let reached = r
                .path
                .iter()
                .position(|q| Vec2::new(q[0] - at[0], q[1] - at[1]).length() < 0.5);
            let fell = r.terminated();
            let last = r.path.last().map_or([s.0.x, s.0.y], |q| [q[0], q[1]]);
            report.covered_camera.push(CameraTrial {
                policy: p.name.clone(),
                env: r.env,
                start: [s.0.x, s.0.y, s.1],
                success: advance < 0.5 && reached.is_some() && !fell,
                advance_while_covered_m: advance,
                reached_goal_at_s: reached.map(|k| (k + 1) as f32 * dt),
                fell,
                end_cause: r.end_cause.clone(),
                final_xy: last,
            });
            report
                .paths
                .paths
                .push((COVERED_CAMERA, p.name.clone(), r.path.clone()));
        }
        if record {
            let success = report
                .covered_camera
                .iter()
                .rev()
                .find(|t| t.env == 0)
                .is_some_and(|t| t.success);
            report.recordings.push(Recording {
                scenario: COVERED_CAMERA.into(),
                policy: p.name.clone(),
                success,
                frames: std::mem::take(&mut frames),
            });
        }
        progress(&p.name, COVERED_CAMERA);
    }
    report.rates = rates(&report);
    Ok(report)
}

fn rates(report: &ScenarioReport) -> Vec<ScenarioRate> {
    let mut out = Vec::new();
    for p in &report.policies {
        let mut push = |scenario: &str, outcomes: Vec<(bool, bool)>| {
            let trials = outcomes.len();
            let successes = outcomes.iter().filter(|o| o.0).count();
            let falls = outcomes.iter().filter(|o| o.1).count();
            let (lo, hi) = wilson(successes, trials);
            out.push(ScenarioRate {
                scenario: scenario.into(),
                policy: p.clone(),
                trials,
                successes,
                falls,
                rate: successes as f64 / trials.max(1) as f64,
                ci95: [lo, hi],
            });
        };
        push(
            BOX_EDGE,
            report
                .box_edge
                .iter()
                .filter(|t| &t.policy == p)
                .map(|t| (t.success, t.fell))
                .collect(),
        );
        push(
            COVERED_CAMERA,
            report
                .covered_camera
                .iter()
                .filter(|t| &t.policy == p)
                .map(|t| (t.success, t.fell))
                .collect(),
        );
    }
    out
}

/// Base x (m) against time (s) of every trial, one panel per scenario and a colour per policy: the
/// box's front edge and the end of the cover are marked.
///
/// # Errors
/// If the file cannot be drawn.
pub fn plot_scenarios(path: &Path, report: &ScenarioReport) -> anyhow::Result<()> {
    let paths = &report.paths;
    init_fonts()?;
    let e = |x: &dyn std::fmt::Display| anyhow::anyhow!("{}: {x}", path.display());
    let root = BitMapBackend::new(path, (1200, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let panels = root.split_evenly((1, 2));
    let dt = paths.dt as f64;
    for (k, (area, scenario)) in panels.iter().zip([BOX_EDGE, COVERED_CAMERA]).enumerate() {
        let (title, steps, mark, mark_label) = if k == 0 {
            (
                "box edge: forward command 0.6 m/s, map missing beyond the box",
                report.config.box_steps,
                (report.config.box_x[1]) as f64,
                "box's front edge",
            )
        } else {
            (
                "covered front camera: goal 8 m ahead, cover removed at 10 s",
                report.config.camera_steps,
                report.config.goal_distance as f64,
                "goal",
            )
        };
        let t_max = steps as f64 * dt;
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_max, -1.0..(mark + 2.0))
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("forward progress of the base from the start (m)")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()
            .map_err(|x| e(&x))?;
        let grey = RGBColor(120, 120, 120);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, mark), (t_max, mark)],
                grey.stroke_width(2),
            )))
            .map_err(|x| e(&x))?
            .label(mark_label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], grey.stroke_width(2))
            });
        if k == 1 {
            let c = report.config.covered_seconds as f64;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(c, -1.0), (c, mark + 2.0)],
                    grey.stroke_width(1),
                )))
                .map_err(|x| e(&x))?;
        }
        for (pi, policy) in report.policies.iter().enumerate() {
            let col = PALETTE[pi % PALETTE.len()];
            let mut first = true;
            for tr in paths
                .paths
                .iter()
                .filter(|t| t.0 == scenario && &t.1 == policy)
            {
                let x0 = tr.2.first().map_or(0.0, |p| p[0]) as f64;
                let pts: Vec<(f64, f64)> =
                    tr.2.iter()
                        .enumerate()
                        .map(|(s, p)| ((s + 1) as f64 * dt, p[0] as f64 - x0))
                        .collect();
                let s = chart
                    .draw_series(std::iter::once(PathElement::new(
                        pts,
                        col.mix(0.7).stroke_width(1),
                    )))
                    .map_err(|x| e(&x))?;
                if first {
                    let r = report.rate(scenario, policy);
                    s.label(format!(
                        "{policy}: {}/{} succeed",
                        r.map_or(0, |r| r.successes),
                        r.map_or(0, |r| r.trials)
                    ))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2))
                    });
                    first = false;
                }
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// The base paths of every trial, for [`plot_scenarios`]: (scenario, policy, path).
#[derive(Clone, Debug, Default)]
pub struct ScenarioPaths {
    /// Policy step (s).
    pub dt: f32,
    /// (scenario, policy, base positions per step).
    pub paths: Vec<(&'static str, String, Vec<[f32; 3]>)>,
}

/// Write `{scenario}.gif` (at most 100 frames, 5 frames/s) and a still
/// `{scenario}.png` for every recording of `report` into `out`: the box edge at the closest approach
/// to the edge while on the box, the covered camera half-way through the cover. Returns the files.
///
/// # Errors
/// If a file cannot be written.
pub fn write_animations(
    report: &ScenarioReport,
    out: &Path,
) -> anyhow::Result<Vec<std::path::PathBuf>> {
    let cfg = &report.config;
    let bx1 = report.box_world[1];
    let mut files = Vec::new();
    for rec in &report.recordings {
        let Some(first) = rec.frames.first() else {
            continue;
        };
        let (x0, y0) = (first.base[0] as f64, first.base[1] as f64);
        let (x, z) = if rec.scenario == BOX_EDGE {
            ((x0 - 2.0, bx1 as f64 + 2.5), (-0.2, 1.5))
        } else {
            ((x0 - 1.0, x0 + cfg.goal_distance as f64 + 1.5), (-0.2, 1.0))
        };
        let map = report
            .map(&rec.scenario)
            .ok_or_else(|| anyhow::anyhow!("no terrain recorded for {}", rec.scenario))?;
        // 80 frames keep a 20 s trial's animation under 2 MB (100 made 2.1 MB)
        let stride = rec.frames.len().div_ceil(80).max(1);
        let spec = GifSpec {
            title: format!(
                "{}: {} ({})",
                rec.scenario.replace('_', " "),
                rec.policy,
                if rec.success { "success" } else { "failure" }
            ),
            x,
            y: (y0 - 2.0, y0 + 2.0),
            z,
            grid: map.grid(),
            stride,
            // real time: one frame per `stride` policy steps of 20 ms
            delay_ms: 20 * stride as u32,
            variance_max: 0.05,
        };
        let gif = out.join(format!("{}.gif", rec.scenario));
        write_gif(&gif, &rec.frames, &spec)?;
        let still = if rec.scenario == BOX_EDGE {
            rec.frames
                .iter()
                .filter(|f| f.base[0] <= bx1)
                .max_by(|a, b| a.base[0].total_cmp(&b.base[0]))
        } else {
            rec.frames.iter().find(|f| f.t >= 0.5 * cfg.covered_seconds)
        };
        if let Some(f) = still.or(rec.frames.last()) {
            let png = out.join(format!("{}.png", rec.scenario));
            write_frame_png(&png, f, &spec)?;
            files.push(png);
        }
        files.push(gif);
    }
    Ok(files)
}
