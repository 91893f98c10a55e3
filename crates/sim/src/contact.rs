//! A contact generator for robot shapes against the terrain [`HeightField`], plugged into rapier's
//! narrow phase as a query dispatcher ([`GroundContacts`], chained to parry's default dispatcher).
//!
//! parry's generic heightfield path visits every triangle under the shape's box through a per-triangle
//! sub-manifold map (hash map entry, manifold take/push, a dynamic dispatch and a triangle projection
//! per triangle) and leaves one manifold per triangle to rapier's clustering; a foot ball meets ~9
//! triangles of the 0.05 m grid per step. It also keeps a workspace, which makes rapier rebuild its
//! solver contact graph from scratch every step. Here:
//!
//! - **Any shape** whose box (padded by the prediction distance) lies entirely above the highest grid
//!   vertex under it gets no contact after reading those few heights; no workspace is kept.
//! - **A ball** over the regular grid: the closest point of each triangle under its box, keeping only
//!   the genuine local minima of the distance over the surface: a face contact whenever the centre
//!   projects inside a triangle (normal = face normal, signed depth), an edge or vertex contact only
//!   where no triangle sharing that edge or vertex is closer (a convex edge or corner; on a flat or
//!   concave crease the faces win). One manifold per contact (one on open ground, two or three in an
//!   inner corner), written in place so a ball's warm-start impulse survives from step to step.
//! - **Other shapes** (capsules, boxes) near the ground fall back to parry's own heightfield path.
//!
//! The ball contacts are tested against parry's on random poses over random terrain (see the tests):
//! the same deepest contact (point, depth, normal), and every contact kept here is one parry finds.
//! What parry finds beyond these are the near-duplicates on the edges and vertices next to the
//! deepest face (normals tilted towards the ball's centre), which rapier's clustering merged into the
//! face contact anyway.

use rapier3d::geometry::{ContactData, ContactManifoldData};
use rapier3d::math::{Pose, Real, Vector};
use rapier3d::parry::bounding_volume::BoundingVolume;
use rapier3d::parry::query::{
    ClosestPoints, Contact, ContactManifold, ContactManifoldsWorkspace, DefaultQueryDispatcher,
    NonlinearRigidMotion, PersistentQueryDispatcher, QueryDispatcher, ShapeCastHit,
    ShapeCastOptions, ShapeDistance, ShapeIntersection, TrackedContact, TypedWorkspaceData,
    Unsupported, WorkspaceData, details::NormalConstraints,
};
use rapier3d::parry::shape::{HeightField, PackedFeatureId, Shape};

type Manifold = ContactManifold<ContactManifoldData, ContactData>;

/// Most triangles a ball's box may cover before the generic path takes over (a 3 × 3-cell box: 18).
const MAX_CANDIDATES: usize = 48;
/// Most contacts (manifolds) kept for one ball.
const MAX_CONTACTS: usize = 4;
/// Distance slack when comparing a vertex or edge contact with the faces around it (m).
const EPS: Real = 1.0e-6;

/// rapier query dispatcher for robot shapes against a [`HeightField`]; every other pair (and every
/// non-manifold query) is `Unsupported`, so chain it before parry's default:
/// `NarrowPhase::with_query_dispatcher(GroundContacts.chain(DefaultQueryDispatcher))`.
#[derive(Debug, Clone, Copy, Default)]
pub struct GroundContacts;

/// The workspace a [`GroundContacts`] pair holds only on steps where its manifold list changed shape
/// (count, or more than one manifold). rapier treats a pair with a workspace as composite (unstable
/// manifold ordinals) and rebuilds its solver contact graph; a stable single manifold needs no such
/// rebuild, so the workspace is `None` otherwise.
///
/// Snapshots ([`crate::world::RobotWorld::snapshot`]): rapier cannot deserialize a custom workspace,
/// so this marker serializes as an empty parry trimesh workspace ([`restored_marker`]), which parry
/// never gives a heightfield–convex pair; a pair holding one after a restore is treated exactly like
/// one holding this marker (the next update replaces it either way).
#[derive(Debug, Clone, Copy)]
struct Restructured;

impl WorkspaceData for Restructured {
    fn as_typed_workspace_data(&self) -> TypedWorkspaceData<'_> {
        restored_marker().0.as_typed_workspace_data()
    }

    fn clone_dyn(&self) -> Box<dyn WorkspaceData> {
        Box::new(*self)
    }
}

/// An empty parry trimesh workspace (the type is not nameable outside parry, so it is decoded from
/// its serialized form: variant 0 of `TypedWorkspaceData`, no interferences, an empty box).
fn restored_marker() -> &'static ContactManifoldsWorkspace {
    static MARKER: std::sync::OnceLock<ContactManifoldsWorkspace> = std::sync::OnceLock::new();
    MARKER.get_or_init(|| {
        #[derive(serde::Serialize)]
        enum Typed {
            TriMesh(Vec<u32>, [[f32; 3]; 2], Vec<u32>),
        }
        let empty = Typed::TriMesh(Vec::new(), [[f32::MAX; 3], [-f32::MAX; 3]], Vec::new());
        let bytes = postcard::to_stdvec(&empty).expect("serializes");
        postcard::from_bytes(&bytes).expect("an empty parry trimesh workspace")
    })
}

/// Whether a pair's workspace is ours (none, the marker, or the marker as a restore leaves it).
fn is_ours(workspace: &Option<ContactManifoldsWorkspace>) -> bool {
    workspace.as_ref().is_none_or(|w| {
        w.0.downcast_ref::<Restructured>().is_some()
            || matches!(
                w.0.as_typed_workspace_data(),
                TypedWorkspaceData::TriMeshShapeContactManifoldsWorkspace(_)
            )
    })
}

impl QueryDispatcher for GroundContacts {
    fn intersection_test(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
    ) -> Result<ShapeIntersection, Unsupported> {
        Err(Unsupported)
    }

    fn distance(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
    ) -> Result<ShapeDistance, Unsupported> {
        Err(Unsupported)
    }

    fn contact(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
        _: Real,
    ) -> Result<Option<Contact>, Unsupported> {
        Err(Unsupported)
    }

    fn closest_points(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
        _: Real,
    ) -> Result<ClosestPoints, Unsupported> {
        Err(Unsupported)
    }

    fn cast_shapes(
        &self,
        _: &Pose,
        _: Vector,
        _: &dyn Shape,
        _: &dyn Shape,
        _: ShapeCastOptions,
    ) -> Result<Option<ShapeCastHit>, Unsupported> {
        Err(Unsupported)
    }

    fn cast_shapes_nonlinear(
        &self,
        _: &NonlinearRigidMotion,
        _: &dyn Shape,
        _: &NonlinearRigidMotion,
        _: &dyn Shape,
        _: Real,
        _: Real,
        _: bool,
    ) -> Result<Option<ShapeCastHit>, Unsupported> {
        Err(Unsupported)
    }
}

impl PersistentQueryDispatcher<ContactManifoldData, ContactData> for GroundContacts {
    fn contact_manifolds(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        prediction: Real,
        manifolds: &mut Vec<Manifold>,
        workspace: &mut Option<ContactManifoldsWorkspace>,
    ) -> Result<(), Unsupported> {
        let (hf, other, pose, flipped) = if let Some(hf) = g1.as_heightfield() {
            (hf, g2, *pos12, false)
        } else if let Some(hf) = g2.as_heightfield() {
            (hf, g1, pos12.inverse(), true)
        } else {
            return Err(Unsupported);
        };
        if other.as_composite_shape().is_some() || other.as_heightfield().is_some() {
            return Err(Unsupported);
        }
        // Whether the manifolds came from parry's path (its workspace) or from ours.
        let ours = is_ours(workspace);
        let old_len = manifolds.len();
        let aabb = other.compute_aabb(&pose).loosened(prediction);
        let Some(cells) = CellRange::under(hf, aabb.mins, aabb.maxs) else {
            finish(manifolds, workspace, 0, old_len, ours);
            return Ok(());
        };
        if aabb.mins.y > cells.max_height(hf) {
            finish(manifolds, workspace, 0, old_len, ours);
            return Ok(());
        }
        let fallback = || {
            if !ours {
                return true;
            }
            other.as_ball().is_none()
                || cells.num_triangles() > MAX_CANDIDATES
                || !cells.plain_cells(hf)
        };
        if fallback() {
            if ours {
                manifolds.clear();
                *workspace = None;
            }
            return DefaultQueryDispatcher
                .contact_manifolds(pos12, g1, g2, prediction, manifolds, workspace);
        }
        let radius = other.as_ball().map_or(0.0, |b| b.radius);
        let mut found = [BallContact::default(); MAX_CONTACTS];
        let n = ball_contacts(hf, &cells, pose.translation, radius, prediction, &mut found);
        for (k, c) in found[..n].iter().enumerate() {
            // Point on the ball in its own frame.
            let n2 = pose.rotation.inverse() * -c.normal;
            let p2 = n2 * radius;
            let contact = TrackedContact::flipped(
                c.point,
                p2,
                c.feature,
                PackedFeatureId::face(0),
                c.dist,
                flipped,
            );
            if k == manifolds.len() {
                let (s1, s2) = if flipped {
                    (0, c.triangle)
                } else {
                    (c.triangle, 0)
                };
                manifolds.push(ContactManifold::with_data(
                    s1,
                    s2,
                    ContactManifoldData::default(),
                ));
            }
            let m = &mut manifolds[k];
            if flipped {
                m.subshape2 = c.triangle;
                m.local_n1 = n2;
                m.local_n2 = c.normal;
            } else {
                m.subshape1 = c.triangle;
                m.local_n1 = c.normal;
                m.local_n2 = n2;
            }
            if m.points.len() == 1 {
                m.points[0].copy_geometry_from(contact);
            } else {
                m.points.clear();
                m.points.push(contact);
            }
        }
        finish(manifolds, workspace, n, old_len, ours);
        Ok(())
    }

    fn contact_manifold_convex_convex(
        &self,
        _: &Pose,
        _: &dyn Shape,
        _: &dyn Shape,
        _: Option<&dyn NormalConstraints>,
        _: Option<&dyn NormalConstraints>,
        _: Real,
        _: &mut Manifold,
    ) -> Result<(), Unsupported> {
        Err(Unsupported)
    }
}

/// Keep the first `n` manifolds and flag the pair as restructured when the list changed shape.
fn finish(
    manifolds: &mut Vec<Manifold>,
    workspace: &mut Option<ContactManifoldsWorkspace>,
    n: usize,
    old_len: usize,
    ours: bool,
) {
    manifolds.truncate(n);
    let restructured = !ours || n != old_len || n > 1;
    *workspace = restructured.then(|| ContactManifoldsWorkspace(Box::new(Restructured)));
}

/// The grid cells under a box, in the heightfield's local frame: rows `i0..=i1` (along z) and columns
/// `j0..=j1` (along x), clamped to the grid.
#[derive(Debug, Clone, Copy)]
struct CellRange {
    i0: usize,
    i1: usize,
    j0: usize,
    j1: usize,
}

impl CellRange {
    fn under(hf: &HeightField, mins: Vector, maxs: Vector) -> Option<CellRange> {
        let s = hf.scale();
        let (nz, nx) = (hf.nrows(), hf.ncols());
        let (cw, ch) = (hf.cell_width(), hf.cell_height());
        let fx0 = (mins.x + 0.5 * s.x) / cw;
        let fx1 = (maxs.x + 0.5 * s.x) / cw;
        let fz0 = (mins.z + 0.5 * s.z) / ch;
        let fz1 = (maxs.z + 0.5 * s.z) / ch;
        if fx1 < 0.0 || fz1 < 0.0 || fx0 > nx as Real || fz0 > nz as Real || fx0.is_nan() {
            return None;
        }
        // `as usize` truncates, which is the floor once clamped at 0 (and avoids a libm `floorf`).
        let clamp = |f: Real, n: usize| (f.max(0.0) as usize).min(n - 1);
        Some(CellRange {
            i0: clamp(fz0, nz),
            i1: clamp(fz1, nz),
            j0: clamp(fx0, nx),
            j1: clamp(fx1, nx),
        })
    }

    fn num_triangles(&self) -> usize {
        2 * (self.i1 - self.i0 + 1) * (self.j1 - self.j0 + 1)
    }

    /// Highest vertex of these cells (scaled).
    fn max_height(&self, hf: &HeightField) -> Real {
        let h = hf.heights();
        let rows = h.nrows();
        let data = h.data();
        let mut m = Real::NEG_INFINITY;
        for j in self.j0..=self.j1 + 1 {
            for &y in &data[j * rows + self.i0..=j * rows + self.i1 + 1] {
                m = m.max(y);
            }
        }
        m * hf.scale().y
    }

    /// No cell has a status flag (removed triangles, zig-zag split): the plain triangulation.
    fn plain_cells(&self, hf: &HeightField) -> bool {
        (self.j0..=self.j1).all(|j| (self.i0..=self.i1).all(|i| hf.cell_status(i, j).is_empty()))
    }
}

/// One ball contact in the heightfield's frame.
#[derive(Debug, Clone, Copy)]
struct BallContact {
    /// Point on the surface.
    point: Vector,
    /// Unit normal from the surface towards the ball centre.
    normal: Vector,
    /// Signed distance between the ball surface and the terrain along the normal.
    dist: Real,
    /// Triangle id (parry's numbering).
    triangle: u32,
    /// Feature of the heightfield the contact lies on.
    feature: PackedFeatureId,
}

impl Default for BallContact {
    fn default() -> Self {
        BallContact {
            point: Vector::ZERO,
            normal: Vector::Y,
            dist: 0.0,
            triangle: 0,
            feature: PackedFeatureId::UNKNOWN,
        }
    }
}

/// Where on a triangle the closest point lies: its face, an edge (two vertex ids, ascending), or a
/// vertex (id).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Feature {
    Face,
    Edge(u32, u32),
    Vertex(u32),
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    point: Vector,
    /// Unsigned distance from the centre to `point`.
    dist: Real,
    /// Signed distance of the centre above the triangle's plane.
    above: Real,
    face_normal: Vector,
    feature: Feature,
    vids: [u32; 3],
    triangle: u32,
}

impl Default for Candidate {
    fn default() -> Self {
        Candidate {
            point: Vector::ZERO,
            dist: 0.0,
            above: 0.0,
            face_normal: Vector::Y,
            feature: Feature::Face,
            vids: [0; 3],
            triangle: 0,
        }
    }
}

/// Closest point of triangle `(a, b, c)` (vertex ids `v`) to `p`, and its feature (Ericson,
/// *Real-Time Collision Detection* §5.1.5, written for this use).
fn closest_on_triangle(p: Vector, t: [Vector; 3], v: [u32; 3]) -> (Vector, Feature) {
    let [a, b, c] = t;
    let edge = |x: u32, y: u32| Feature::Edge(x.min(y), x.max(y));
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, Feature::Vertex(v[0]));
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (b, Feature::Vertex(v[1]));
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let w = d1 / (d1 - d3);
        return (a + ab * w, edge(v[0], v[1]));
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (c, Feature::Vertex(v[2]));
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + ac * w, edge(v[0], v[2]));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, edge(v[1], v[2]));
    }
    let denom = 1.0 / (va + vb + vc);
    let v_ = vb * denom;
    let w = vc * denom;
    (a + ab * v_ + ac * w, Feature::Face)
}

/// The ball's contacts with the triangles of `cells`, deepest first, into `out`; returns the count.
fn ball_contacts(
    hf: &HeightField,
    cells: &CellRange,
    centre: Vector,
    radius: Real,
    prediction: Real,
    out: &mut [BallContact; MAX_CONTACTS],
) -> usize {
    let reach = radius + prediction;
    let heights = hf.heights();
    let rows = heights.nrows();
    let data = heights.data();
    let s = hf.scale();
    let (cw, ch) = (hf.cell_width(), hf.cell_height());
    let mut cand = [Candidate::default(); MAX_CANDIDATES];
    let mut nc = 0;
    for j in cells.j0..=cells.j1 {
        let x0 = -0.5 * s.x + cw * j as Real;
        let x1 = x0 + cw;
        for i in cells.i0..=cells.i1 {
            let z0 = -0.5 * s.z + ch * i as Real;
            let z1 = z0 + ch;
            let v00 = (i + j * rows) as u32;
            let v10 = v00 + 1;
            let v01 = v00 + rows as u32;
            let v11 = v01 + 1;
            let y = |v: u32| data[v as usize] * s.y;
            let (y00, y10, y01, y11) = (y(v00), y(v10), y(v01), y(v11));
            if y00.min(y10).min(y01).min(y11) > centre.y + reach {
                continue;
            }
            let p00 = Vector::new(x0, y00, z0);
            let p10 = Vector::new(x0, y10, z1);
            let p01 = Vector::new(x1, y01, z0);
            let p11 = Vector::new(x1, y11, z1);
            // parry's split: (p00, p10, p01) is the "left" triangle 2k, (p10, p11, p01) the right 2k+1.
            let base = 2 * (i + j * (rows - 1)) as u32;
            for (t, v, tid) in [
                ([p00, p10, p01], [v00, v10, v01], base),
                ([p10, p11, p01], [v10, v11, v01], base + 1),
            ] {
                let (point, feature) = closest_on_triangle(centre, t, v);
                let d = centre - point;
                let dist = d.length();
                let n = (t[1] - t[0]).cross(t[2] - t[0]);
                let face_normal = n.normalize_or(Vector::Y);
                let above = (centre - t[0]).dot(face_normal);
                if dist <= reach || (feature == Feature::Face && above <= reach) {
                    cand[nc] = Candidate {
                        point,
                        dist,
                        above,
                        face_normal,
                        feature,
                        vids: v,
                        triangle: tid,
                    };
                    nc += 1;
                }
            }
        }
    }
    let cand = &cand[..nc];
    let mut n = 0;
    for (k, c) in cand.iter().enumerate() {
        let contact = match c.feature {
            Feature::Face => BallContact {
                point: c.point,
                normal: c.face_normal,
                dist: c.above - radius,
                triangle: c.triangle,
                feature: PackedFeatureId::face(c.triangle),
            },
            _ if c.above < 0.0 || c.dist <= EPS => continue,
            f => {
                let shares = |o: &Candidate| match f {
                    Feature::Edge(a, b) => o.vids.contains(&a) && o.vids.contains(&b),
                    Feature::Vertex(a) => o.vids.contains(&a),
                    Feature::Face => false,
                };
                // A local minimum: no triangle around this edge or vertex is closer, and the first
                // of the triangles that share it reports it.
                // (A face through the point at the same distance is the same contact.)
                let beaten = cand.iter().enumerate().any(|(q, o)| {
                    q != k
                        && shares(o)
                        && (o.dist < c.dist - EPS
                            || (o.dist <= c.dist + EPS
                                && (o.feature == Feature::Face || (q < k && o.feature == f))))
                });
                if beaten {
                    continue;
                }
                let id = match f {
                    Feature::Vertex(a) => PackedFeatureId::vertex(a),
                    Feature::Edge(a, b) => PackedFeatureId::edge(edge_code(a, b, rows as u32)),
                    Feature::Face => unreachable!(),
                };
                BallContact {
                    point: c.point,
                    normal: (centre - c.point) / c.dist,
                    dist: c.dist - radius,
                    triangle: c.triangle,
                    feature: id,
                }
            }
        };
        if contact.dist > prediction {
            continue;
        }
        // Two triangles may report one contact (a centre over their shared edge).
        let dup = |o: &BallContact| {
            (o.point - contact.point).length_squared() < EPS * EPS
                && o.normal.dot(contact.normal) > 1.0 - EPS
        };
        if out[..n].iter().any(dup) {
            continue;
        }
        // Insert by depth, keeping the deepest MAX_CONTACTS.
        let mut at = n.min(MAX_CONTACTS);
        while at > 0 && out[at - 1].dist > contact.dist {
            at -= 1;
        }
        if at < MAX_CONTACTS {
            let end = n.min(MAX_CONTACTS - 1);
            out.copy_within(at..end, at + 1);
            out[at] = contact;
            n = (n + 1).min(MAX_CONTACTS);
        }
    }
    n
}

/// A unique id for the grid edge between vertices `a < b` (`rows` vertices per column).
fn edge_code(a: u32, b: u32, rows: u32) -> u32 {
    let kind = match b - a {
        1 => 0,
        d if d == rows => 1,
        _ => 2,
    };
    3 * a + kind
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rapier3d::math::Rotation;
    use rapier3d::parry::shape::{Ball, Capsule, Cuboid};
    use rapier3d::parry::utils::Array2;

    const CELL: Real = 0.05;
    const N: usize = 16;

    /// A 16 × 16-vertex heightfield at 0.05 m, in parry's layout, from `h(row, col)`.
    fn field(h: impl Fn(usize, usize) -> Real) -> HeightField {
        let mut data = vec![0.0; N * N];
        for j in 0..N {
            for i in 0..N {
                data[i + j * N] = h(i, j);
            }
        }
        let side = (N - 1) as Real * CELL;
        HeightField::new(Array2::new(N, N, data), Vector::new(side, 1.0, side))
    }

    fn ours(
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        prediction: Real,
    ) -> (Vec<Manifold>, Option<ContactManifoldsWorkspace>) {
        let mut m = Vec::new();
        let mut w = None;
        GroundContacts
            .contact_manifolds(pos12, g1, g2, prediction, &mut m, &mut w)
            .unwrap();
        (m, w)
    }

    fn parry(pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape, prediction: Real) -> Vec<Manifold> {
        let mut m = Vec::new();
        let mut w = None;
        DefaultQueryDispatcher
            .contact_manifolds(pos12, g1, g2, prediction, &mut m, &mut w)
            .unwrap();
        m
    }

    /// (point on shape 1, normal in shape 1's frame, distance) of every contact point.
    fn points(m: &[Manifold]) -> Vec<(Vector, Vector, Real)> {
        m.iter()
            .flat_map(|m| {
                m.points
                    .iter()
                    .map(move |p| (p.local_p1, m.local_n1, p.dist))
            })
            .collect()
    }

    /// Surface height under local `(x, z)` on parry's triangulation.
    fn surface(hf: &HeightField, x: Real, z: Real) -> Real {
        use rapier3d::parry::query::{Ray, RayCast};
        let ray = Ray::new(Vector::new(x, 100.0, z), Vector::NEG_Y);
        100.0 - hf.cast_local_ray(&ray, 1.0e3, true).unwrap()
    }

    /// Random balls over flat, rough, stepped and sloped terrain, both pair orders: every contact we
    /// keep is one parry finds (same point, normal and depth), the deepest contact is parry's
    /// deepest, and we find a contact exactly when parry does.
    #[test]
    fn ball_contacts_agree_with_parry() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let rough: Vec<Real> = (0..N * N).map(|_| rng.random_range(-0.03..0.03)).collect();
        let fields = [
            field(|_, _| 0.1),
            field(|i, j| rough[i + j * N]),
            field(|i, j| if i + j > 14 { 0.2 } else { 0.0 }),
            field(|i, j| if j > 7 { 0.15 } else { 0.0 } + if i > 9 { 0.04 } else { 0.0 }),
            field(|i, j| 0.3 * i as Real * CELL - 0.1 * j as Real * CELL),
        ];
        let prediction = 0.005;
        let (mut checked, mut multi) = (0, 0);
        for (f, hf) in fields.iter().enumerate() {
            for trial in 0..400 {
                let radius = if trial % 2 == 0 { 0.03 } else { 0.045 };
                let ball = Ball::new(radius);
                let half = 0.5 * (N - 1) as Real * CELL - 0.1;
                let (x, z) = (rng.random_range(-half..half), rng.random_range(-half..half));
                // Centres above the surface: below it parry's triangles push the ball down (no
                // pseudo-normals), see `a_ball_below_the_surface_is_pushed_up`.
                let y = surface(hf, x, z) + rng.random_range(0.3 * radius..radius + 0.01);
                let rot = Rotation::from_scaled_axis(Vector::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                ));
                let pose = Pose::from_parts(Vector::new(x, y, z), rot);
                let expect = points(&parry(&pose, hf, &ball, prediction));
                let (m, _) = ours(&pose, hf, &ball, prediction);
                let got = points(&m);
                let ctx = format!("field {f} trial {trial} at {x} {y} {z} r {radius}");
                let close = |a: &(Vector, Vector, Real), b: &(Vector, Vector, Real)| {
                    (a.0 - b.0).length() < 1e-4 && a.1.dot(b.1) > 0.9999 && (a.2 - b.2).abs() < 1e-4
                };
                for g in &got {
                    assert!(
                        expect.iter().any(|e| close(e, g)),
                        "{ctx}: {g:?} not among parry's {expect:?}"
                    );
                }
                let min = |v: &[(Vector, Vector, Real)]| {
                    v.iter().map(|p| p.2).fold(Real::INFINITY, Real::min)
                };
                let within = expect.iter().any(|e| e.2 <= prediction);
                assert_eq!(
                    !got.is_empty(),
                    within,
                    "{ctx}: ours {got:?} parry {expect:?}"
                );
                if within {
                    assert!(
                        (min(&got) - min(&expect)).abs() < 1e-5,
                        "{ctx}: deepest {got:?} vs {expect:?}"
                    );
                    checked += 1;
                }
                multi += (got.len() > 1) as usize;
                // The same contacts with the ball as the first shape.
                let (mf, _) = ours(&pose.inverse(), &ball, hf, prediction);
                let flipped = points(&mf);
                assert_eq!(flipped.len(), got.len(), "{ctx}");
                for (a, b) in flipped.iter().zip(&got) {
                    assert!((a.2 - b.2).abs() < 1e-6, "{ctx}");
                    let n_world = rot * a.1;
                    assert!(n_world.dot(-b.1) > 0.9999, "{ctx}: {n_world} vs {}", b.1);
                    let p_world = pose.transform_point(a.0);
                    let on_hf = b.0 + b.1 * b.2;
                    assert!((p_world - on_hf).length() < 1e-4, "{ctx}");
                }
            }
        }
        assert!(checked > 1000, "{checked} poses in contact");
        assert!(multi > 10, "{multi} poses with several contacts (creases)");
    }

    /// One contact on flat ground, pointing up, with the right depth, whatever the ball's position
    /// relative to the triangle edges and vertices.
    #[test]
    fn flat_ground_gives_one_vertical_contact() {
        let hf = field(|_, _| 0.0);
        let ball = Ball::new(0.03);
        for (x, z) in [(0.0, 0.0), (0.025, 0.025), (0.0123, 0.031), (-0.05, 0.05)] {
            let pose = Pose::translation(x, 0.028, z);
            let (m, w) = ours(&pose, &hf, &ball, 0.005);
            let p = points(&m);
            assert_eq!(p.len(), 1, "({x}, {z}): {p:?}");
            assert!((p[0].1 - Vector::Y).length() < 1e-6, "{p:?}");
            assert!((p[0].2 + 0.002).abs() < 1e-6, "{p:?}");
            assert!((p[0].0 - Vector::new(x, 0.0, z)).length() < 1e-6, "{p:?}");
            assert!(w.is_some(), "a new contact restructures the pair");
            // Same contact again: one manifold in place, no workspace (no solver-graph rebuild), and
            // the warm-start data kept.
            let mut m = m;
            m[0].points[0].data.impulse = 3.0;
            let mut w = None;
            GroundContacts
                .contact_manifolds(&pose, &hf, &ball, 0.005, &mut m, &mut w)
                .unwrap();
            assert_eq!(m.len(), 1);
            assert!(w.is_none());
            assert_eq!(m[0].points[0].data.impulse, 3.0);
        }
    }

    /// A ball whose centre sank below flat ground is pushed back up (parry's per-triangle contact
    /// would point down there).
    #[test]
    fn a_ball_below_the_surface_is_pushed_up() {
        let hf = field(|_, _| 0.1);
        let ball = Ball::new(0.03);
        let pose = Pose::translation(0.011, 0.09, -0.02);
        let (m, _) = ours(&pose, &hf, &ball, 0.005);
        let p = points(&m);
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(
            (p[0].1 - Vector::Y).length() < 1e-6 && (p[0].2 + 0.04).abs() < 1e-6,
            "{p:?}"
        );
    }

    /// A ball in the inner corner of a step touches both the floor and the riser.
    #[test]
    fn inner_corner_gives_floor_and_riser_contacts() {
        // Floor at 0 for columns j <= 7 (x <= x(7)), 0.2 beyond: the riser rises over cell 7.
        let hf = field(|_, j| if j >= 8 { 0.2 } else { 0.0 });
        let x7 = -0.5 * (N - 1) as Real * CELL + 7.0 * CELL;
        let ball = Ball::new(0.03);
        // Riser plane: from (x7, 0) to (x7 + CELL, 0.2); put the ball tangent to the floor and 1 mm
        // into the riser.
        let riser_n = Vector::new(-0.2, CELL, 0.0).normalize();
        let y = 0.0299;
        // Distance of (x, y) to the riser line is radius - 0.001.
        let x = x7 + (0.0299 * riser_n.y - (0.03 - 0.001)) / -riser_n.x;
        let pose = Pose::translation(x, y, 0.01);
        let (m, w) = ours(&pose, &hf, &ball, 0.005);
        let p = points(&m);
        assert_eq!(p.len(), 2, "{p:?}");
        assert!(
            w.is_some(),
            "two manifolds: rapier must treat the pair as composite"
        );
        assert!(p.iter().any(|c| (c.1 - Vector::Y).length() < 1e-5));
        assert!(
            p.iter()
                .any(|c| (c.1 - riser_n).length() < 1e-5 && (c.2 + 0.001).abs() < 1e-5)
        );
    }

    /// Shapes above the terrain get nothing without parry's path (no workspace); boxes and capsules
    /// near it get exactly parry's manifolds.
    #[test]
    fn other_shapes_are_culled_or_left_to_parry() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let hf = field(|i, j| 0.02 * ((i * 7 + j * 3) % 5) as Real);
        let cuboid = Cuboid::new(Vector::new(0.1, 0.05, 0.08));
        let capsule = Capsule::new_y(0.12, 0.0175);
        let shapes: [&dyn Shape; 2] = [&cuboid, &capsule];
        let mut near = 0;
        for _ in 0..200 {
            for s in shapes {
                let rot = Rotation::from_scaled_axis(Vector::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                ));
                let t = Vector::new(
                    rng.random_range(-0.2..0.2),
                    rng.random_range(0.0..0.4),
                    rng.random_range(-0.2..0.2),
                );
                let pose = Pose::from_parts(t, rot);
                let expect = points(&parry(&pose, &hf, s, 0.005));
                let (m, w) = ours(&pose, &hf, s, 0.005);
                let got = points(&m);
                assert_eq!(got.len(), expect.len());
                for (g, e) in got.iter().zip(&expect) {
                    assert!((g.0 - e.0).length() < 1e-6 && (g.2 - e.2).abs() < 1e-6);
                }
                let aabb = s.compute_aabb(&pose);
                if aabb.mins.y > 0.1 {
                    assert!(got.is_empty() && w.is_none());
                } else {
                    near += 1;
                }
            }
        }
        assert!(near > 50, "{near}");
    }
}
