//! Contract: a parry `HeightField` built from `HeightGrid::heights()` with `HeightGrid::parry_layout()`
//! (no reordering of the samples) is the surface `HeightGrid::height` interpolates, so observations and
//! physics agree; bilinear interpolation does not.

use glam::{Quat, Vec2, Vec3};
use parry3d::math::Pose;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::HeightField;
use parry3d::utils::Array2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary_sim::terrain::HeightGrid;

fn rough_grid() -> HeightGrid {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (nx, ny) = (23, 17);
    let heights = (0..nx * ny)
        .map(|_| rng.random_range(-0.3..0.3f32))
        .collect();
    HeightGrid::from_parts(
        Vec2::new(-1.3, 2.1),
        0.05,
        nx,
        ny,
        heights,
        vec![true; nx * ny],
    )
}

#[test]
fn vertical_rays_on_the_parry_heightfield_hit_height() {
    let grid = rough_grid();
    let l = grid.parry_layout();
    let shape = HeightField::new(
        Array2::new(l.nrows, l.ncols, grid.heights().to_vec()),
        Vec3::from(l.scale),
    );
    let [qx, qy, qz, qw] = l.rotation_xyzw;
    let pose = Pose::from_parts(Vec3::from(l.translation), Quat::from_xyzw(qx, qy, qz, qw));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (lo, hi) = (grid.origin(), grid.max_corner());
    let mut max_err = 0.0f32;
    let mut max_bilinear_gap = 0.0f32;
    for _ in 0..2000 {
        let x = rng.random_range(lo.x + 1e-3..hi.x - 1e-3);
        let y = rng.random_range(lo.y + 1e-3..hi.y - 1e-3);
        let ray = Ray::new(Vec3::new(x, y, 10.0), Vec3::new(0.0, 0.0, -1.0));
        let toi = shape
            .cast_ray(&pose, &ray, 100.0, true)
            .expect("the ray must hit the heightfield");
        let z = 10.0 - toi;
        max_err = max_err.max((z - grid.height(x, y)).abs());
        max_bilinear_gap = max_bilinear_gap.max((z - grid.height_bilinear(x, y)).abs());
    }
    assert!(
        max_err < 1e-4,
        "parry and HeightGrid::height differ by up to {max_err} m"
    );
    assert!(
        max_bilinear_gap > 1e-2,
        "bilinear should differ from parry's triangles, max gap {max_bilinear_gap}"
    );
}
