//! One rapier world holding one robot on a (shared) ground shape, stepped with explicit PD torques.
//!
//! Each env owns a [`RobotWorld`]; the ground shape is reference-counted and shared by all worlds. Rapier
//! types stay inside: [`RobotWorld::rapier`] is the escape hatch.

use std::sync::Arc;

use glam::{Quat, Vec3};
use rapier3d::dynamics::{
    ImpulseJointSet, IntegrationParameters, IslandManager, MultibodyJointSet, RigidBodySet,
    SoftBodySet,
};
use rapier3d::geometry::{BroadPhaseBvh, ColliderSet, NarrowPhase};
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, ColliderHandle, InteractionGroups,
    InteractionTestMode, MassProperties, PhysicsWorld, RigidBodyHandle, SharedShape,
};

use crate::robot::{
    GROUND_GROUP, NUM_JOINTS, NUM_LEGS, Part, ROBOT_GROUP, RobotConfig, RobotModel, pd_torque,
};

/// Physics settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhysicsConfig {
    /// Physics time step (s).
    pub dt: f32,
    /// Physics steps per policy step.
    pub decimation: usize,
    /// Rapier solver iterations (substeps of its soft-constraint solver; the joint and contact
    /// constraints are rebuilt at every substep). See [`PhysicsConfig::pgs_iterations`] for the
    /// measured choice of 2.
    pub solver_iterations: usize,
    /// Rapier internal PGS iterations per solver iteration (cheap: they reuse the substep's
    /// constraints). With 64 envs, random actions on mixed terrain (`examples/sim_speed.rs
    /// --joint-error`), the joint constraint error is, as mean / max over envs and 300 steps:
    /// 2 × 4 (the default) 4.4 / 15.5 mm at 1.50 M instructions per env step; 4 × 1 4.7 / 16.6 mm at
    /// 1.69 M; 3 × 2 4.1 / 12.9 mm at 1.58 M; 3 × 1 8.6 / 22.5 mm at 1.51 M; 8 × 1 1.5 / 7.3 mm at 2.46 M.
    /// 2 × 4 trots in place and walks for 20 s without falling (`examples/walk.rs`); 2 × 1 does not.
    pub pgs_iterations: usize,
    /// Warm-start joint impulses from the previous step (rapier's default is off).
    pub warmstart_joints: bool,
    /// Rapier internal stabilisation (unbiased relax) iterations per solver iteration; 0 skips the pass
    /// that removes the position-correction velocity (9% fewer instructions, bouncier contacts).
    pub stabilization_iterations: usize,
    /// Speculative contact distance (m): shapes closer than this to the ground get contact points.
    /// It also pads each collider's box when the narrow phase collects heightfield triangles, so
    /// rapier's default of 0.02 m doubles the triangles a foot sphere is tested against; 0.005 m (the
    /// distance a foot falling at 1 m/s covers in one step) costs ~23% fewer instructions per env step.
    pub prediction_distance: f32,
    /// Robot–terrain contacts from [`crate::contact::GroundContacts`] (balls over the grid directly,
    /// shapes far above the terrain skipped) instead of parry's generic heightfield path.
    pub ground_contacts: bool,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            dt: 0.005,
            decimation: 4,
            solver_iterations: 2,
            pgs_iterations: 4,
            warmstart_joints: true,
            stabilization_iterations: 1,
            prediction_distance: 0.005,
            ground_contacts: true,
        }
    }
}

impl crate::config::Validate for PhysicsConfig {
    fn validate(&self) -> Result<(), crate::SimError> {
        let bad = |field: &str, reason: &str| {
            Err(crate::SimError::InvalidConfig {
                field: format!("physics.{field}"),
                reason: reason.into(),
            })
        };
        if !(self.dt > 0.0 && self.dt <= 0.05) {
            return bad("dt", "must be in (0, 0.05]");
        }
        if self.decimation == 0 {
            return bad("decimation", "must be >= 1");
        }
        if self.solver_iterations == 0 {
            return bad("solver_iterations", "must be >= 1");
        }
        if self.pgs_iterations == 0 {
            return bad("pgs_iterations", "must be >= 1");
        }
        if !(self.prediction_distance >= 0.0 && self.prediction_distance <= 0.5) {
            return bad("prediction_distance", "must be in [0, 0.5]");
        }
        Ok(())
    }
}

/// The ground: a shape shared (by reference count) between worlds, and its pose.
#[derive(Clone)]
pub struct Ground {
    shape: SharedShape,
    translation: Vec3,
    rotation: Quat,
}

impl std::fmt::Debug for Ground {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ground")
            .field("translation", &self.translation)
            .finish()
    }
}

impl Ground {
    /// A flat slab with its top at z = 0, `half_size` metres each way from the origin.
    pub fn flat(half_size: f32) -> Ground {
        Ground {
            shape: SharedShape::cuboid(half_size, half_size, 0.5),
            translation: Vec3::new(0.0, 0.0, -0.5),
            rotation: Quat::IDENTITY,
        }
    }

    /// A heightfield over a regular grid: `heights[iy * nx + ix]` is the height at
    /// `(x0 + ix * cell, y0 + iy * cell)`.
    ///
    /// parry's heightfield lies in its local x-z plane; it is rotated by `Rz(90°) Rx(90°)` so that
    /// its rows run along world +x and its columns along world +y, which makes the row-major world grid
    /// exactly parry's column-major `Array2` (no copy reordering). Each cell `(ix, iy)` is split by
    /// the diagonal from `(ix + 1, iy)` to `(ix, iy + 1)`.
    ///
    /// # Panics
    /// If `heights.len() != nx * ny`, `nx < 2`, `ny < 2` or `cell <= 0`.
    #[track_caller]
    pub fn heightfield(
        nx: usize,
        ny: usize,
        cell: f32,
        origin: [f32; 2],
        heights: &[f32],
    ) -> Ground {
        assert!(
            nx >= 2 && ny >= 2 && cell > 0.0,
            "Ground::heightfield: grid {nx}x{ny}, cell {cell}"
        );
        assert_eq!(
            heights.len(),
            nx * ny,
            "Ground::heightfield: {} heights for a {nx}x{ny} grid",
            heights.len()
        );
        let array = rapier3d::parry::utils::Array2::new(nx, ny, heights.to_vec());
        let sx = (nx - 1) as f32 * cell;
        let sy = (ny - 1) as f32 * cell;
        let shape = SharedShape::heightfield(array, Vec3::new(sy, 1.0, sx));
        let rotation = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2)
            * Quat::from_rotation_x(std::f32::consts::FRAC_PI_2);
        Ground {
            shape,
            translation: Vec3::new(origin[0] + 0.5 * sx, origin[1] + 0.5 * sy, 0.0),
            rotation,
        }
    }

    /// The physics surface of a terrain [`HeightGrid`](crate::terrain::HeightGrid) (its
    /// [`parry_layout`](crate::terrain::HeightGrid::parry_layout)); one copy of the heights, shared by
    /// every world that clones this `Ground`.
    pub fn from_grid(grid: &crate::terrain::HeightGrid) -> Ground {
        let l = grid.parry_layout();
        let array = rapier3d::parry::utils::Array2::new(l.nrows, l.ncols, grid.heights().to_vec());
        let [x, y, z, w] = l.rotation_xyzw;
        Ground {
            shape: SharedShape::heightfield(array, Vec3::from(l.scale)),
            translation: Vec3::from(l.translation),
            rotation: Quat::from_xyzw(x, y, z, w),
        }
    }

    /// Height of the ground under `(x, y)` by a downward ray (`None` off the ground).
    pub fn height_at(&self, x: f32, y: f32) -> Option<f32> {
        use rapier3d::parry::query::Ray;
        let pose = rapier3d::math::Pose::from_parts(self.translation, self.rotation);
        let ray = Ray::new(Vec3::new(x, y, 1.0e3), Vec3::NEG_Z);
        self.shape
            .cast_ray(&pose, &ray, 2.0e3, true)
            .map(|toi| 1.0e3 - toi)
    }
}

/// Kinematic state of the robot, world frame unless noted.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RobotState {
    /// Base position.
    pub base_pos: Vec3,
    /// Base orientation (base to world).
    pub base_rot: Quat,
    /// Base linear velocity (world).
    pub base_linvel: Vec3,
    /// Base angular velocity (world).
    pub base_angvel: Vec3,
    /// Joint positions, joint-table order.
    pub q: [f32; NUM_JOINTS],
    /// Joint velocities.
    pub qd: [f32; NUM_JOINTS],
    /// Foot-sphere centres (world).
    pub feet: [Vec3; NUM_LEGS],
}

/// Ground contacts, world frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Contacts {
    /// Foot in contact.
    pub foot: [bool; NUM_LEGS],
    /// Contact force on each shank body (foot included), N.
    pub foot_force: [Vec3; NUM_LEGS],
    /// Contact normal at each foot (zero without contact).
    pub foot_normal: [Vec3; NUM_LEGS],
    /// Thigh touches the ground.
    pub thigh: [bool; NUM_LEGS],
    /// Shank (other than the foot sphere) touches the ground.
    pub shank: [bool; NUM_LEGS],
    /// Base or hip touches the ground.
    pub base: bool,
    /// Deepest penetration of any of the robot's colliders into the ground (m, >= 0), over the contact
    /// points of the narrow phase's last update (whatever their force). A few millimetres while
    /// walking; the health check ([`crate::task::HealthConfig::max_penetration`]) bounds it.
    pub penetration: f32,
}

const FOOT_TAG: u128 = 1 << 8;
const ROBOT_SHIFT: u32 = 16;

/// A collider counts as touching the ground when its contact force exceeds this (N), as legged_gym.
pub const CONTACT_FORCE: f32 = 1.0;

/// Radius of the ball that stands in for the ground shape in a [`RobotWorld::snapshot`].
const GROUND_PLACEHOLDER_RADIUS: f32 = 1.0e-3;

/// A robot's actuator state and handles, as a snapshot holds it.
#[derive(serde::Serialize, serde::Deserialize)]
struct SlotState {
    bodies: Vec<RigidBodyHandle>,
    colliders: Vec<ColliderHandle>,
    torques: [f32; NUM_JOINTS],
    strength: [f32; NUM_JOINTS],
    external_force: Vec3,
    external_torque: Vec3,
}

impl SlotState {
    fn of(s: &RobotSlot) -> Self {
        SlotState {
            bodies: s.bodies.clone(),
            colliders: s.colliders.clone(),
            torques: s.torques,
            strength: s.strength,
            external_force: s.external_force,
            external_torque: s.external_torque,
        }
    }
}

/// What [`RobotWorld::snapshot`] writes (borrowed); [`WorldState`] is the same layout, owned. The
/// fields are [`PhysicsWorld`]'s serialized ones (its pipelines and CCD solver are workspaces).
#[derive(serde::Serialize)]
struct WorldStateRef<'a> {
    stepped: bool,
    robots: Vec<SlotState>,
    q: &'a [[f32; NUM_JOINTS]],
    qd: &'a [[f32; NUM_JOINTS]],
    gravity: Vec3,
    integration_parameters: &'a IntegrationParameters,
    islands: &'a IslandManager,
    broad_phase: &'a BroadPhaseBvh,
    narrow_phase: &'a NarrowPhase,
    bodies: &'a RigidBodySet,
    colliders: &'a ColliderSet,
    impulse_joints: &'a ImpulseJointSet,
    multibody_joints: &'a MultibodyJointSet,
    soft_bodies: &'a SoftBodySet,
}

/// A decoded [`RobotWorld::snapshot`].
#[derive(serde::Deserialize)]
pub(crate) struct WorldState {
    stepped: bool,
    robots: Vec<SlotState>,
    q: Vec<[f32; NUM_JOINTS]>,
    qd: Vec<[f32; NUM_JOINTS]>,
    gravity: Vec3,
    integration_parameters: IntegrationParameters,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
}

/// Ground friction: robot colliders carry the env's coefficient and pairs combine by `min`, so the
/// ground itself is set high enough never to be the minimum.
const GROUND_FRICTION: f32 = 100.0;

fn part_tag(part: Part, foot: bool) -> u128 {
    match part {
        Part::Base => 1,
        Part::Thigh(l) => 2 + l as u128,
        Part::Shank(l) => 6 + l as u128 + if foot { FOOT_TAG } else { 0 },
    }
}

/// One robot's handles and actuator state inside a [`RobotWorld`].
#[derive(Debug, Clone)]
pub struct RobotSlot {
    bodies: Vec<RigidBodyHandle>,
    colliders: Vec<ColliderHandle>,
    /// Torques applied in the last physics step (joint-table order).
    pub torques: [f32; NUM_JOINTS],
    /// Motor strength multiplier per joint (domain randomisation, 1 = nominal).
    pub strength: [f32; NUM_JOINTS],
    /// External force on the base (world, N), applied every step until changed.
    pub external_force: Vec3,
    /// External torque on the base (world, N·m), applied every step until changed.
    pub external_torque: Vec3,
}

impl RobotSlot {
    /// Rapier handles of the robot's bodies, in model body order (escape hatch).
    pub fn body_handles(&self) -> &[RigidBodyHandle] {
        &self.bodies
    }
}

/// One rapier world with the ground and one or more robots. Robots never collide with each other
/// (collision groups) and form separate islands; putting several in one world lets rapier's solver
/// batch their joints and contacts in SIMD lanes, which is ~1.9× faster per robot than one world each
/// (`crates/sim/examples/world_layout.rs`).
pub struct RobotWorld {
    world: PhysicsWorld,
    ground: ColliderHandle,
    model: Arc<RobotModel>,
    robots: Vec<RobotSlot>,
    q: Vec<[f32; NUM_JOINTS]>,
    qd: Vec<[f32; NUM_JOINTS]>,
    /// Whether rapier has stepped this world at least once (the ground collider's change flags are
    /// then clear; see [`RobotWorld::restore`]).
    stepped: bool,
    /// The narrow phase uses [`crate::contact::GroundContacts`].
    ground_contacts: bool,
}

impl std::fmt::Debug for RobotWorld {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotWorld")
            .field("model", &self.model)
            .field("robots", &self.robots.len())
            .finish()
    }
}

impl RobotWorld {
    /// A world with the ground and one robot standing in `robot.default_pose` at `base_pos`.
    pub fn new(
        model: Arc<RobotModel>,
        ground: &Ground,
        physics: &PhysicsConfig,
        robot: &RobotConfig,
        base_pos: Vec3,
    ) -> RobotWorld {
        RobotWorld::with_robots(model, ground, physics, robot, &[base_pos])
    }

    /// A world with the ground and one robot per entry of `base_positions`, each standing in
    /// `robot.default_pose`.
    pub fn with_robots(
        model: Arc<RobotModel>,
        ground: &Ground,
        physics: &PhysicsConfig,
        robot: &RobotConfig,
        base_positions: &[Vec3],
    ) -> RobotWorld {
        let mut world = PhysicsWorld::new();
        if physics.ground_contacts {
            use rapier3d::parry::query::{DefaultQueryDispatcher, QueryDispatcher};
            world.narrow_phase = rapier3d::geometry::NarrowPhase::with_query_dispatcher(
                crate::contact::GroundContacts.chain(DefaultQueryDispatcher),
            );
        }
        world.gravity = Vec3::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = physics.dt;
        world.integration_parameters.num_solver_iterations = physics.solver_iterations;
        world.integration_parameters.max_ccd_substeps = 0;
        world.integration_parameters.num_internal_pgs_iterations = physics.pgs_iterations;
        world.integration_parameters.warmstart_joints = physics.warmstart_joints;
        world
            .integration_parameters
            .num_internal_stabilization_iterations = physics.stabilization_iterations;
        world.integration_parameters.normalized_prediction_distance = physics.prediction_distance;
        let ground_collider = ColliderBuilder::new(ground.shape.clone())
            .position(rapier3d::math::Pose::from_parts(
                ground.translation,
                ground.rotation,
            ))
            .friction(GROUND_FRICTION)
            .friction_combine_rule(CoefficientCombineRule::Min)
            .collision_groups(InteractionGroups::new(
                GROUND_GROUP,
                ROBOT_GROUP,
                InteractionTestMode::And,
            ))
            .build();
        let ground = world.insert_collider(ground_collider, None);
        let mut robots = Vec::with_capacity(base_positions.len());
        for r in 0..base_positions.len() {
            let mut template = model.template.clone();
            // Tag colliders with robot index and part; the foot is the sphere at the foot centre.
            for (b, link) in template.links.iter_mut().enumerate() {
                let part = model.parts[b];
                link.body.user_data = r as u128;
                for co in &mut link.colliders {
                    let c = &mut co.collider;
                    let foot = match part {
                        Part::Shank(l) => {
                            let (fb, centre, _) = model.feet[l];
                            fb == b
                                && c.shape().as_ball().is_some()
                                && (c.position().translation - centre.as_vec3()).length() < 1e-4
                        }
                        _ => false,
                    };
                    c.user_data = part_tag(part, foot) | ((r as u128) << ROBOT_SHIFT);
                    c.set_friction(robot.friction);
                    c.set_friction_combine_rule(CoefficientCombineRule::Min);
                }
            }
            let handles = template.insert_using_impulse_joints(
                &mut world.bodies,
                &mut world.colliders,
                &mut world.impulse_joints,
            );
            robots.push(RobotSlot {
                bodies: handles.links.iter().map(|l| l.body).collect(),
                colliders: handles
                    .links
                    .iter()
                    .flat_map(|l| l.colliders.iter().map(|c| c.handle))
                    .collect(),
                torques: [0.0; NUM_JOINTS],
                strength: [1.0; NUM_JOINTS],
                external_force: Vec3::ZERO,
                external_torque: Vec3::ZERO,
            });
        }
        let n = robots.len();
        let mut rw = RobotWorld {
            world,
            ground,
            model,
            robots,
            q: vec![[0.0; NUM_JOINTS]; n],
            qd: vec![[0.0; NUM_JOINTS]; n],
            stepped: false,
            ground_contacts: physics.ground_contacts,
        };
        for (r, p) in base_positions.iter().enumerate() {
            rw.reset(r, *p, Quat::IDENTITY, &robot.default_pose);
        }
        rw
    }

    /// The model this world was built from.
    pub fn model(&self) -> &Arc<RobotModel> {
        &self.model
    }

    /// Number of robots in this world.
    pub fn num_robots(&self) -> usize {
        self.robots.len()
    }

    /// Robot `r`'s handles and actuator state.
    pub fn robot(&self, r: usize) -> &RobotSlot {
        &self.robots[r]
    }

    /// Robot `r`'s actuator state, mutable (strength, external wrench).
    pub fn robot_mut(&mut self, r: usize) -> &mut RobotSlot {
        &mut self.robots[r]
    }

    /// Teleport robot `r`: base pose, joint positions `q` (joint-table order), all velocities zero,
    /// external wrench and torques cleared, bodies re-enabled.
    pub fn reset(&mut self, r: usize, base_pos: Vec3, base_rot: Quat, q: &[f32; NUM_JOINTS]) {
        let poses = self.model.body_poses(q);
        let slot = &mut self.robots[r];
        for (b, h) in slot.bodies.iter().enumerate() {
            let p = &poses[b];
            let rot = (base_rot * p.rot.as_quat()).normalize();
            let pos = base_pos + base_rot * p.pos.as_vec3();
            let body = &mut self.world.bodies[*h];
            body.set_enabled(true);
            body.set_position(rapier3d::math::Pose::from_parts(pos, rot), true);
            body.set_linvel(Vec3::ZERO, true);
            body.set_angvel(Vec3::ZERO, true);
            body.reset_forces(true);
            body.reset_torques(true);
        }
        slot.torques = [0.0; NUM_JOINTS];
        slot.external_force = Vec3::ZERO;
        slot.external_torque = Vec3::ZERO;
    }

    /// Set the friction coefficient between robot `r` and the ground.
    pub fn set_friction(&mut self, r: usize, mu: f32) {
        for &c in &self.robots[r].colliders {
            self.world.colliders[c].set_friction(mu);
        }
    }

    /// Add `mass` kg to robot `r`'s base (at its centre of mass; inertia scaled by the same ratio).
    /// Replaces any previous added mass; the total is kept above 5% of the nominal base mass.
    pub fn set_added_base_mass(&mut self, r: usize, mass: f32) {
        let body = &self.model.urdf.bodies[0];
        let m0 = body.mass as f32;
        let m = (m0 + mass).max(0.05 * m0);
        let inertia = body.inertia.as_mat3() * (m / m0);
        let props = MassProperties::with_inertia_matrix(body.com.as_vec3(), m, inertia);
        self.world.bodies[self.robots[r].bodies[0]].set_additional_mass_properties(props, true);
    }

    /// Joint positions and velocities of robot `r`, joint-table order. Impulse joints have no angle
    /// accessor: the angle is the twist of the child's rotation relative to the parent's joint frame
    /// about the axis.
    pub fn joint_state(&self, r: usize, q: &mut [f32; NUM_JOINTS], qd: &mut [f32; NUM_JOINTS]) {
        let bodies = &self.robots[r].bodies;
        for (k, j) in self.model.joints.iter().enumerate() {
            let p = &self.world.bodies[bodies[j.parent]];
            let c = &self.world.bodies[bodies[j.child]];
            let frame = *p.rotation() * j.rot;
            let rel = frame.inverse() * *c.rotation();
            let twist = Vec3::new(rel.x, rel.y, rel.z).dot(j.axis);
            let mut a = 2.0 * twist.atan2(rel.w);
            if a > std::f32::consts::PI {
                a -= std::f32::consts::TAU;
            } else if a < -std::f32::consts::PI {
                a += std::f32::consts::TAU;
            }
            q[k] = a;
            qd[k] = (c.angvel() - p.angvel()).dot(frame * j.axis);
        }
    }

    /// Largest joint constraint violation of robot `r`: the distance between each joint's anchor on the
    /// parent and on the child body (m). Impulse joints satisfy it only approximately; it measures
    /// solver creep.
    pub fn joint_error(&self, r: usize) -> f32 {
        let bodies = &self.robots[r].bodies;
        let mut worst = 0.0f32;
        for j in &self.model.joints {
            let p = &self.world.bodies[bodies[j.parent]];
            let c = &self.world.bodies[bodies[j.child]];
            let anchor = p.position().transform_point(j.pos);
            worst = worst.max((anchor - c.translation()).length());
        }
        worst
    }

    /// Full kinematic state of robot `r`.
    pub fn state(&self, r: usize, out: &mut RobotState) {
        let bodies = &self.robots[r].bodies;
        let base = &self.world.bodies[bodies[0]];
        out.base_pos = base.translation();
        out.base_rot = *base.rotation();
        out.base_linvel = base.linvel();
        out.base_angvel = base.angvel();
        self.joint_state(r, &mut out.q, &mut out.qd);
        for leg in 0..NUM_LEGS {
            let (b, c, _) = self.model.feet[leg];
            let body = &self.world.bodies[bodies[b]];
            out.feet[leg] = body.position().transform_point(c.as_vec3());
        }
    }

    /// The leg skeleton of robot `r` (world): per leg (LF, RF, LH, RH) the HAA, HFE and KFE joint
    /// positions (the origins of the hip, thigh and shank bodies) and the foot-sphere centre, for
    /// drawing the robot.
    pub fn skeleton(&self, r: usize) -> [[Vec3; 4]; NUM_LEGS] {
        let bodies = &self.robots[r].bodies;
        let mut out = [[Vec3::ZERO; 4]; NUM_LEGS];
        for (leg, chain) in out.iter_mut().enumerate() {
            for j in 0..3 {
                let child = self.model.joints[3 * leg + j].child;
                chain[j] = self.world.bodies[bodies[child]].translation();
            }
            let (b, c, _) = self.model.feet[leg];
            chain[3] = self.world.bodies[bodies[b]]
                .position()
                .transform_point(c.as_vec3());
        }
        out
    }

    /// One physics step of every robot: PD torques towards `targets[r]` (joint-table order), the
    /// external wrenches, then rapier's step. `ok[r]` is cleared if robot `r`'s state became non-finite
    /// (rapier quarantined one of its bodies, or a joint reading is NaN); reset it.
    ///
    /// # Panics
    /// If `targets` or `ok` does not have one entry per robot.
    #[track_caller]
    pub fn step(&mut self, targets: &[[f32; NUM_JOINTS]], robot: &RobotConfig, ok: &mut [bool]) {
        let n = self.robots.len();
        assert!(
            targets.len() == n && ok.len() == n,
            "RobotWorld::step: {n} robots need {n} targets and flags, got {} and {}",
            targets.len(),
            ok.len()
        );
        for r in 0..n {
            let (mut q, mut qd) = (self.q[r], self.qd[r]);
            self.joint_state(r, &mut q, &mut qd);
            let slot = &mut self.robots[r];
            for h in &slot.bodies {
                let b = &mut self.world.bodies[*h];
                b.reset_torques(false);
                b.reset_forces(false);
            }
            for (k, j) in self.model.joints.iter().enumerate() {
                let tau = pd_torque(robot, slot.strength[k], targets[r][k], q[k], qd[k]);
                slot.torques[k] = tau;
                let axis = *self.world.bodies[slot.bodies[j.parent]].rotation() * j.rot * j.axis;
                self.world.bodies[slot.bodies[j.child]].add_torque(tau * axis, false);
                self.world.bodies[slot.bodies[j.parent]].add_torque(-tau * axis, false);
            }
            let base = &mut self.world.bodies[slot.bodies[0]];
            base.add_force(slot.external_force, false);
            base.add_torque(slot.external_torque, false);
            if !q.iter().chain(qd.iter()).all(|v| v.is_finite()) {
                ok[r] = false;
            }
            self.q[r] = q;
            self.qd[r] = qd;
        }
        self.world.step();
        self.stepped = true;
        for h in self.world.quarantine().bodies() {
            if let Some(b) = self.world.bodies.get(*h) {
                let r = b.user_data as usize;
                if r < n {
                    ok[r] = false;
                }
            }
        }
        for r in 0..n {
            if !self.world.bodies[self.robots[r].bodies[0]]
                .translation()
                .is_finite()
            {
                ok[r] = false;
            }
        }
    }

    /// Ground contacts of every robot after the last physics step (a contact counts above
    /// [`CONTACT_FORCE`]), and each robot's deepest penetration into the ground.
    ///
    /// # Panics
    /// If `out` does not have one entry per robot.
    #[track_caller]
    pub fn contacts(&self, out: &mut [Contacts]) {
        assert_eq!(
            out.len(),
            self.robots.len(),
            "RobotWorld::contacts: one entry per robot"
        );
        for c in out.iter_mut() {
            *c = Contacts::default();
        }
        let inv_dt = 1.0 / self.world.integration_parameters.dt;
        for pair in self.world.narrow_phase.contact_pairs_with(self.ground) {
            if !pair.has_any_active_contact() {
                continue;
            }
            let (other, sign) = if pair.collider1 == self.ground {
                (pair.collider2, 1.0)
            } else {
                (pair.collider1, -1.0)
            };
            let Some(co) = self.world.colliders.get(other) else {
                continue;
            };
            let tag = co.user_data;
            let Some(out) = out.get_mut((tag >> ROBOT_SHIFT) as usize) else {
                continue;
            };
            for m in pair.manifolds() {
                for p in &m.points {
                    out.penetration = out.penetration.max(-p.dist);
                }
            }
            let force = sign * pair.total_impulse() * inv_dt;
            if force.length() < CONTACT_FORCE {
                continue;
            }
            let leg = ((tag & 0xff) as usize).saturating_sub(6);
            match tag & 0xff {
                1 => out.base = true,
                2..=5 => out.thigh[(tag & 0xff) as usize - 2] = true,
                6..=9 if tag & FOOT_TAG != 0 => {
                    out.foot[leg] = true;
                    out.foot_force[leg] += force;
                    if let Some(m) = pair.manifolds().first() {
                        out.foot_normal[leg] = sign * m.data.normal;
                    }
                }
                6..=9 => {
                    out.shank[leg] = true;
                    out.foot_force[leg] += force;
                }
                _ => {}
            }
        }
    }

    /// The complete dynamic state of this world as bytes ([postcard] of rapier's own serde
    /// representation): every rigid body, collider, joint (with its warm-start impulses), the island
    /// manager, the broad-phase tree and pairs, the narrow phase's contact graph and manifolds (with
    /// their warm-start impulses and recycling state), and each robot's actuator state.
    ///
    /// The shared ground shape is not included: it is swapped for a tiny placeholder in a copy of the
    /// collider set before writing, and [`RobotWorld::restore`] puts this world's own shape back.
    pub fn snapshot(&self) -> Vec<u8> {
        let mut colliders = self.world.colliders.clone();
        colliders[self.ground].set_shape(SharedShape::ball(GROUND_PLACEHOLDER_RADIUS));
        let w = &self.world;
        let state = WorldStateRef {
            stepped: self.stepped,
            robots: self.robots.iter().map(SlotState::of).collect(),
            q: &self.q,
            qd: &self.qd,
            gravity: w.gravity,
            integration_parameters: &w.integration_parameters,
            islands: &w.islands,
            broad_phase: &w.broad_phase,
            narrow_phase: &w.narrow_phase,
            bodies: &w.bodies,
            colliders: &colliders,
            impulse_joints: &w.impulse_joints,
            multibody_joints: &w.multibody_joints,
            soft_bodies: &w.soft_bodies,
        };
        postcard::to_stdvec(&state).expect("rapier world state serializes")
    }

    /// Restore a [`RobotWorld::snapshot`] taken of a world built the same way (same model, robot
    /// count, ground and physics config): afterwards this world steps exactly as the snapshotted one
    /// would have. The ground collider is rebuilt around this world's own (shared) shape with the
    /// change flags rapier would have left on it, so that nothing but the snapshot decides the next
    /// steps.
    ///
    /// # Errors
    /// [`SimError::Snapshot`](crate::SimError::Snapshot) (field `world`) if the bytes do not decode or
    /// describe a different robot layout; this world is then unchanged.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<(), crate::SimError> {
        let st = self.decode(bytes)?;
        self.apply(st);
        Ok(())
    }

    /// Decode and check a [`RobotWorld::snapshot`] against this world without changing it.
    pub(crate) fn decode(&self, bytes: &[u8]) -> Result<WorldState, crate::SimError> {
        let bad = |reason: String| crate::SimError::Snapshot {
            field: "world".into(),
            reason,
        };
        let st: WorldState = postcard::from_bytes(bytes).map_err(|e| bad(e.to_string()))?;
        if st.robots.len() != self.robots.len()
            || st.q.len() != self.robots.len()
            || st.qd.len() != self.robots.len()
        {
            return Err(bad(format!(
                "holds {} robots, this world {}",
                st.robots.len(),
                self.robots.len()
            )));
        }
        for (r, (a, b)) in st.robots.iter().zip(&self.robots).enumerate() {
            if a.bodies != b.bodies || a.colliders != b.colliders {
                return Err(bad(format!(
                    "robot {r}'s bodies or colliders differ from this world's"
                )));
            }
        }
        if st
            .colliders
            .get(self.ground)
            .is_none_or(|c| c.shape().as_ball().is_none())
        {
            return Err(bad("has no ground placeholder collider".into()));
        }
        Ok(st)
    }

    /// Install a decoded snapshot (see [`RobotWorld::restore`]).
    pub(crate) fn apply(&mut self, st: WorldState) {
        let mut colliders = st.colliders;
        let mut ground = self.clean_ground(st.stepped);
        std::mem::swap(&mut colliders[self.ground], &mut ground);
        let w = &mut self.world;
        w.gravity = st.gravity;
        w.integration_parameters = st.integration_parameters;
        w.islands = st.islands;
        w.broad_phase = st.broad_phase;
        w.narrow_phase = st.narrow_phase;
        if self.ground_contacts {
            use rapier3d::parry::query::{DefaultQueryDispatcher, QueryDispatcher};
            w.narrow_phase
                .set_query_dispatcher(crate::contact::GroundContacts.chain(DefaultQueryDispatcher));
        }
        w.bodies = st.bodies;
        w.colliders = colliders;
        w.impulse_joints = st.impulse_joints;
        w.multibody_joints = st.multibody_joints;
        w.soft_bodies = st.soft_bodies;
        w.physics_pipeline = rapier3d::pipeline::PhysicsPipeline::new();
        w.collision_pipeline = rapier3d::pipeline::CollisionPipeline::new();
        w.ccd_solver = rapier3d::dynamics::CCDSolver::new();
        for (slot, s) in self.robots.iter_mut().zip(&st.robots) {
            slot.torques = s.torques;
            slot.strength = s.strength;
            slot.external_force = s.external_force;
            slot.external_torque = s.external_torque;
        }
        self.q = st.q;
        self.qd = st.qd;
        self.stepped = st.stepped;
    }

    /// This world's ground collider as rapier leaves it: fresh from insertion (every change flag set)
    /// or, once the world has stepped, with its change flags cleared; in both cases marked as in the
    /// modified set, where the snapshot's placeholder put it (rapier's user-change pass ignores an
    /// entry without change flags, and a snapshot of the restored world is byte-identical).
    fn clean_ground(&self, stepped: bool) -> rapier3d::geometry::Collider {
        let mut scratch = PhysicsWorld::new();
        let h = scratch.insert_collider(self.world.colliders[self.ground].clone(), None);
        if stepped {
            scratch.step();
        }
        // `IndexMut` marks the collider as in the modified set.
        let c: &mut rapier3d::geometry::Collider = &mut scratch.colliders[h];
        c.clone()
    }

    /// Escape hatch: the underlying rapier world.
    pub fn rapier(&self) -> &PhysicsWorld {
        &self.world
    }

    /// Escape hatch, mutable.
    pub fn rapier_mut(&mut self) -> &mut PhysicsWorld {
        &mut self.world
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Standing on flat ground for 2 s with the default pose as target: the robot holds its height, the
    /// joints do not creep, all four feet carry the weight (contact forces sum to m·g).
    #[test]
    fn stands_on_flat_ground() {
        let model = RobotModel::anymal_d();
        let robot = RobotConfig::default();
        let physics = PhysicsConfig::default();
        let mut w = RobotWorld::new(
            model.clone(),
            &Ground::flat(5.0),
            &physics,
            &robot,
            Vec3::new(0.0, 0.0, 0.6),
        );
        let mut st = RobotState::default();
        let mut ct = Contacts::default();
        let mut ok = [true];
        for _ in 0..400 {
            w.step(&[robot.default_pose], &robot, &mut ok);
        }
        assert!(ok[0]);
        w.state(0, &mut st);
        w.contacts(std::slice::from_mut(&mut ct));
        assert!(
            st.base_pos.z > 0.5 && st.base_pos.z < 0.6,
            "{:?}",
            st.base_pos
        );
        assert!(ct.foot.iter().all(|&c| c), "{ct:?}");
        assert!(!ct.base && !ct.thigh.iter().any(|&c| c));
        let fz: f32 = ct.foot_force.iter().map(|f| f.z).sum();
        let mg = model.urdf.total_mass() as f32 * 9.81;
        assert!((fz - mg).abs() < 0.1 * mg, "sum fz {fz} vs m g {mg}");
        assert!(
            ct.foot_normal.iter().all(|n| (n.z - 1.0).abs() < 1e-3),
            "{ct:?}"
        );
        assert!(w.joint_error(0) < 2e-3, "{}", w.joint_error(0));
        // Joint angles read back from the bodies are near the targets (steady-state error under load).
        for k in 0..NUM_JOINTS {
            assert!(
                (st.q[k] - robot.default_pose[k]).abs() < 0.3,
                "joint {k}: {:?}",
                st.q
            );
        }
    }

    /// Added base mass changes the total mass the feet carry (and keeps the base dynamic).
    #[test]
    fn added_base_mass_is_carried_by_the_feet() {
        let model = RobotModel::anymal_d();
        let robot = RobotConfig::default();
        let mut w = RobotWorld::new(
            model.clone(),
            &Ground::flat(5.0),
            &PhysicsConfig::default(),
            &robot,
            Vec3::new(0.0, 0.0, 0.6),
        );
        w.set_added_base_mass(0, 5.0);
        w.reset(
            0,
            Vec3::new(0.0, 0.0, 0.6),
            Quat::IDENTITY,
            &robot.default_pose,
        );
        let mut ok = [true];
        for _ in 0..400 {
            w.step(&[robot.default_pose], &robot, &mut ok);
        }
        let mut ct = Contacts::default();
        w.contacts(std::slice::from_mut(&mut ct));
        let fz: f32 = ct.foot_force.iter().map(|f| f.z).sum();
        let mg = (model.urdf.total_mass() as f32 + 5.0) * 9.81;
        assert!((fz - mg).abs() < 0.1 * mg, "sum fz {fz} vs (m + 5) g {mg}");
    }

    /// Robots sharing a world do not touch each other and each carries its own weight.
    #[test]
    fn robots_in_one_world_are_independent() {
        let model = RobotModel::anymal_d();
        let robot = RobotConfig::default();
        let starts = [
            Vec3::new(0.0, 0.0, 0.6),
            Vec3::new(0.3, 0.0, 0.6),
            Vec3::new(5.0, 0.0, 0.6),
        ];
        let mut w = RobotWorld::with_robots(
            model.clone(),
            &Ground::flat(10.0),
            &PhysicsConfig::default(),
            &robot,
            &starts,
        );
        let mut ok = [true; 3];
        for _ in 0..300 {
            w.step(&[robot.default_pose; 3], &robot, &mut ok);
        }
        assert_eq!(ok, [true; 3]);
        let mut ct = [Contacts::default(); 3];
        w.contacts(&mut ct);
        let mg = model.urdf.total_mass() as f32 * 9.81;
        let mut st = RobotState::default();
        for r in 0..3 {
            let fz: f32 = ct[r].foot_force.iter().map(|f| f.z).sum();
            assert!((fz - mg).abs() < 0.1 * mg, "robot {r}: {fz} vs {mg}");
            w.state(r, &mut st);
            // Overlapping robots 0 and 1 pass through each other: both stand where they started.
            assert!(
                (st.base_pos.x - starts[r].x).abs() < 0.05 && st.base_pos.z > 0.5,
                "{r}: {:?}",
                st.base_pos
            );
        }
    }

    /// A restored snapshot continues bit for bit (contacts, warm starts, islands, broad phase), on
    /// a heightfield ground with the custom contact generator.
    #[test]
    fn snapshot_restores_bit_identically() {
        let model = RobotModel::anymal_d();
        let robot = RobotConfig::default();
        let physics = PhysicsConfig::default();
        let (nx, ny, cell) = (81, 81, 0.05);
        let heights: Vec<f32> = (0..nx * ny)
            .map(|k| 0.03 * ((k % nx) as f32 * 0.7).sin() * ((k / nx) as f32 * 0.4).cos())
            .collect();
        let ground = Ground::heightfield(nx, ny, cell, [-2.0, -2.0], &heights);
        let starts = [Vec3::new(0.0, 0.0, 0.62), Vec3::new(0.4, 0.5, 0.62)];
        let make = || RobotWorld::with_robots(model.clone(), &ground, &physics, &robot, &starts);
        let mut a = make();
        let mut ok = [true; 2];
        let targets = |t: usize| {
            let mut q = [robot.default_pose; 2];
            for (r, row) in q.iter_mut().enumerate() {
                for (k, v) in row.iter_mut().enumerate() {
                    *v += 0.3 * ((t * 7 + k * 3 + r) as f32 * 0.37).sin();
                }
            }
            q
        };
        for t in 0..60 {
            a.step(&targets(t), &robot, &mut ok);
        }
        let snap = a.snapshot();
        let mut b = make();
        b.restore(&snap).unwrap();
        let mut sa = RobotState::default();
        let mut sb = RobotState::default();
        for t in 60..160 {
            a.step(&targets(t), &robot, &mut ok);
            b.step(&targets(t), &robot, &mut ok);
            for r in 0..2 {
                a.state(r, &mut sa);
                b.state(r, &mut sb);
                assert_eq!(format!("{sa:?}"), format!("{sb:?}"), "step {t}, robot {r}");
            }
        }
        assert_eq!(a.snapshot(), b.snapshot());
    }

    /// The heightfield's rows run along +x and columns along +y: a ramp in x reads back in x.
    #[test]
    fn heightfield_layout_matches_the_world_grid() {
        let (nx, ny, cell) = (11, 6, 0.5);
        let heights: Vec<f32> = (0..ny)
            .flat_map(|_iy| (0..nx).map(|ix| 0.1 * ix as f32))
            .collect();
        let g = Ground::heightfield(nx, ny, cell, [-1.0, 2.0], &heights);
        for (x, y) in [(-1.0, 2.0), (0.25, 3.1), (3.9, 4.4)] {
            let h = g.height_at(x, y).unwrap();
            let expect = 0.1 * (x + 1.0) / cell;
            assert!((h - expect).abs() < 1e-4, "({x}, {y}): {h} vs {expect}");
        }
        let heights: Vec<f32> = (0..ny)
            .flat_map(|iy| (0..nx).map(move |_| 0.2 * iy as f32))
            .collect();
        let g = Ground::heightfield(nx, ny, cell, [-1.0, 2.0], &heights);
        let h = g.height_at(1.0, 3.25).unwrap();
        assert!((h - 0.2 * 2.5).abs() < 1e-4, "{h}");
        assert!(g.height_at(-2.0, 0.0).is_none());
    }
}
