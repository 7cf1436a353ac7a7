//! Tests of the tip camera: analytic depths, parry parity pixel by pixel,
//! determinism, typed errors, watertightness, SIMD = scalar bitwise.

use std::f64::consts::TAU;

use glam::{DVec2, Quat, Vec2, Vec3};
use rapier3d::parry::query::{Ray, RayCast};
use rapier3d::parry::shape::TriMesh;

use super::chunks::*;
use super::cull::*;
use super::raster::*;
use super::shade::*;
use super::transform::*;
use super::view::*;
use super::simd::SimdLevel;
use super::Renderer;
use crate::config::{CameraConfig, ColonModelName};
use crate::sim::colon::ColonModel;

fn config(width: u32, height: u32) -> CameraConfig {
    CameraConfig { width, height, ..CameraConfig::default() }
}

fn render(r: &mut Renderer, model: &ColonModel, pose: &CameraPose, cam: &CameraConfig) -> (Vec<u8>, Vec<f32>) {
    let n = cam.width as usize * cam.height as usize;
    let (mut rgb, mut depth) = (vec![0u8; 3 * n], vec![0f32; n]);
    r.render(model, pose, cam, &mut rgb, &mut depth).expect("render");
    (rgb, depth)
}

/// Nearest positive hit of the 2-D ray `o + t·d` with the closed polygon `poly`.
fn polygon_hit(o: DVec2, d: DVec2, poly: &[DVec2]) -> f64 {
    let mut best = f64::INFINITY;
    for k in 0..poly.len() {
        let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
        let e = b - a;
        let den = d.perp_dot(e);
        if den.abs() < 1e-15 {
            continue;
        }
        let t = (a - o).perp_dot(e) / den;
        let u = (a - o).perp_dot(d) / den;
        if t > 0.0 && (0.0..=1.0).contains(&u) {
            best = best.min(t);
        }
    }
    best
}

/// The straight tube's cross-section: the inscribed 48-gon of radius `r`,
/// its first vertex at the angle the mesh builder chose.
fn tube_polygon(model: &ColonModel, r: f64) -> Vec<DVec2> {
    let v0 = model.mesh.vertices[0];
    let phase = (v0.y as f64).atan2(v0.x as f64);
    let n = model.mesh.per_ring;
    (0..n).map(|k| DVec2::from_angle(phase + TAU * k as f64 / n as f64) * r).collect()
}

#[test]
fn straight_tube_forward_sees_the_end_cap_at_its_analytic_depth() {
    let model = ColonModel::straight_tube(300.0, 20.0);
    let cam = config(64, 64);
    let pose = CameraPose::new(Vec3::new(0.0, 0.0, 50.0), Quat::IDENTITY);
    let (_, depth) = render(&mut Renderer::new(), &model, &pose, &cam);
    let centre = depth[32 * 64 + 32];
    assert!((centre - 250.0).abs() < 2.5, "centre depth {centre}");
    // The tube is closed around the camera: every pixel sees the wall or the cap.
    assert!(depth.iter().all(|&z| z > 0.5 && z <= 250.0 + 0.01), "a pixel escapes the tube");
}

/// The end cap is drawn as an opening: at 25 mm from it, the pixels that
/// see it keep its depth but are black on every SIMD level, while the wall
/// around it is lit (before, the head-on cap was the brightest thing in view).
#[test]
fn the_end_cap_keeps_its_depth_but_returns_no_light() {
    let model = ColonModel::straight_tube(300.0, 20.0);
    let cam = CameraConfig { fov_deg: 100.0, ..config(64, 64) };
    let pose = CameraPose::new(Vec3::new(0.0, 0.0, 275.0), Quat::IDENTITY);
    for level in SimdLevel::available() {
        let mut r = Renderer::new();
        assert!(r.set_simd(level));
        let (rgb, depth) = render(&mut r, &model, &pose, &cam);
        let on_cap: Vec<usize> = (0..64 * 64).filter(|&p| r.ids[p] != NO_TRIANGLE && r.ids[p] as usize >= model.mesh.cap_start).collect();
        assert!(on_cap.len() > 200, "{level:?}: {} cap pixels", on_cap.len());
        assert!(on_cap.iter().all(|&p| (depth[p] - 25.0).abs() < 0.05), "{level:?}: the cap's depth");
        assert!(on_cap.iter().all(|&p| rgb[3 * p..3 * p + 3] == [0, 0, 0]), "{level:?}: a cap pixel is lit");
        let wall_lit = (0..64 * 64).filter(|&p| (r.ids[p] as usize) < model.mesh.cap_start && rgb[3 * p] > 20).count();
        assert!(wall_lit > 500, "{level:?}: {wall_lit} lit wall pixels");
    }
}

#[test]
fn straight_tube_sideways_sees_the_polygonal_wall_everywhere() {
    let model = ColonModel::straight_tube(300.0, 20.0);
    let poly = tube_polygon(&model, 20.0);
    let cam = config(48, 40);
    let intr = Intrinsics::from_config(&cam);
    let mut r = Renderer::new();
    for offset in [0.0f32, 6.0] {
        let origin = Vec3::new(0.0, -offset, 50.0);
        let pose = CameraPose::looking(origin, Vec3::X, Vec3::Z);
        let (_, depth) = render(&mut r, &model, &pose, &cam);
        let mut worst = 0.0f64;
        for j in 0..intr.height {
            for i in 0..intr.width {
                let w = pose.rotation * intr.ray(i, j);
                let o = DVec2::new(origin.x as f64, origin.y as f64);
                let t = polygon_hit(o, DVec2::new(w.x as f64, w.y as f64), &poly);
                // The ray parameter along `R·(x, y, 1)` is the z-depth itself.
                let err = (depth[j * intr.width + i] as f64 - t).abs() / t;
                worst = worst.max(err);
            }
        }
        assert!(worst < 0.01, "offset {offset}: worst relative depth error {worst}");
        // The centre ray (almost along +X) meets the 48-gon between its
        // facet middles (r·cos(π/48)) and its vertices (r), offset by the chord.
        let c = depth[(intr.height / 2) * intr.width + intr.width / 2];
        let chord = |r: f32| (r * r - offset * offset).sqrt();
        let flat = 20.0 * (std::f32::consts::PI / 48.0).cos();
        assert!(c > chord(flat) * 0.99 && c < chord(20.0) * 1.01, "offset {offset}: centre depth {c}");
    }
}

/// Camera poses on C1: along the lumen, in its sharpest bend, looking
/// sideways into the wall, and off-axis tilted.
fn c1_poses(model: &ColonModel) -> Vec<(&'static str, CameraPose)> {
    let frames = model.centerline.frames();
    let bend = frames
        .windows(2)
        .enumerate()
        .max_by(|a, b| {
            let ka = (a.1[1].tangent - a.1[0].tangent).length();
            let kb = (b.1[1].tangent - b.1[0].tangent).length();
            ka.total_cmp(&kb).then(b.0.cmp(&a.0))
        })
        .map(|(i, _)| frames[i].s)
        .unwrap();
    let along = model.frame_at(120.0);
    let sharp = model.frame_at(bend - 15.0);
    let side = model.frame_at(250.0);
    let tilt = model.frame_at(450.0);
    let tilt_dir = Quat::from_axis_angle(tilt.binormal, 0.5) * tilt.tangent;
    let r_tilt = model.local_radius(450.0);
    vec![
        ("along", CameraPose::looking(along.pos, along.tangent, along.normal)),
        ("bend", CameraPose::looking(sharp.point_at(0.3 * model.local_radius(sharp.s), 2.0), sharp.tangent, sharp.normal)),
        ("sideways", CameraPose::looking(side.pos, side.normal, side.tangent)),
        ("tilted", CameraPose::looking(tilt.point_at(0.4 * r_tilt, 1.0), tilt_dir, tilt.normal)),
    ]
}

#[test]
fn depth_matches_parry_ray_casts_pixel_by_pixel_on_c1() {
    let model = ColonModel::builtin(ColonModelName::C1);
    let trimesh = TriMesh::new(model.mesh.vertices.clone(), model.mesh.indices.clone()).expect("trimesh");
    let cam = config(64, 48);
    let intr = Intrinsics::from_config(&cam);
    let mut r = Renderer::new();
    for (name, pose) in c1_poses(&model) {
        let (_, depth) = render(&mut r, &model, &pose, &cam);
        let (mut good, mut worst, mut worst_at) = (0usize, 0.0f32, (0, 0, 0.0, 0.0));
        for j in 0..intr.height {
            for i in 0..intr.width {
                let dir = pose.rotation * intr.ray(i, j);
                let ray = Ray::new(pose.position, dir);
                let truth = trimesh.cast_local_ray(&ray, cam.far_mm, false).unwrap_or(cam.far_mm).min(cam.far_mm);
                let got = depth[j * intr.width + i];
                let err = (got - truth).abs();
                if err <= (0.01 * truth).max(0.2) {
                    good += 1;
                }
                if err > worst {
                    (worst, worst_at) = (err, (i, j, got, truth));
                }
            }
        }
        let frac = good as f32 / (intr.width * intr.height) as f32;
        println!("parry check {name}: {:.2}% within 1%/0.2 mm, worst |Δz| {worst:.3} mm at {worst_at:?}", 100.0 * frac);
        assert!(frac >= 0.99, "{name}: only {frac} of pixels agree; worst {worst} at {worst_at:?}");
    }
}

#[test]
fn rendering_is_deterministic_and_history_free() {
    let model = ColonModel::builtin(ColonModelName::C1);
    let other = ColonModel::builtin(ColonModelName::C0);
    let cam = config(64, 64);
    let poses = c1_poses(&model);
    let (a, b) = (poses[0].1, poses[2].1);
    let mut r = Renderer::new();
    let first = render(&mut r, &model, &a, &cam);
    render(&mut r, &model, &b, &cam);
    render(&mut r, &other, &a, &config(32, 16));
    let again = render(&mut r, &model, &a, &cam);
    let fresh = render(&mut Renderer::with_capacity(64, 64), &model, &a, &cam);
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(first.0, again.0);
    assert_eq!(bits(&first.1), bits(&again.1));
    assert_eq!(first.0, fresh.0);
    assert_eq!(bits(&first.1), bits(&fresh.1));
    let moved = render(&mut r, &model, &b, &cam);
    assert_ne!(first.0, moved.0);
    assert_ne!(bits(&first.1), bits(&moved.1));
}

#[test]
fn wrong_buffers_and_bad_cameras_are_typed_errors() {
    let model = ColonModel::straight_tube(100.0, 20.0);
    let pose = CameraPose::new(Vec3::new(0.0, 0.0, 10.0), Quat::IDENTITY);
    let cam = config(16, 8);
    let mut r = Renderer::new();
    let (mut rgb, mut depth) = (vec![7u8; 3 * 128], vec![1f32; 128]);
    assert_eq!(r.render(&model, &pose, &cam, &mut rgb[..380], &mut depth), Err(RenderError::RgbBufferSize { expected: 384, got: 380 }));
    assert_eq!(r.render(&model, &pose, &cam, &mut rgb, &mut depth[..127]), Err(RenderError::DepthBufferSize { expected: 128, got: 127 }));
    assert!(rgb.iter().all(|&v| v == 7) && depth.iter().all(|&v| v == 1.0), "buffers untouched on error");
    let bad = CameraConfig { fov_deg: 180.0, ..cam.clone() };
    assert!(matches!(r.render(&model, &pose, &bad, &mut rgb, &mut depth), Err(RenderError::InvalidCamera(_))));
    let bad = CameraConfig { near_mm: 400.0, ..cam.clone() };
    assert!(matches!(r.render(&model, &pose, &bad, &mut rgb, &mut depth), Err(RenderError::InvalidCamera(_))));
    let nan = CameraPose::new(Vec3::new(f32::NAN, 0.0, 0.0), Quat::IDENTITY);
    assert_eq!(r.render(&model, &nan, &cam, &mut rgb, &mut depth), Err(RenderError::InvalidPose));
    assert!(r.render(&model, &pose, &cam, &mut rgb, &mut depth).is_ok());
}

#[test]
fn pixels_seeing_nothing_get_far_depth_and_black() {
    // Looking out of the open entry of the tube: nothing but the rim.
    let model = ColonModel::straight_tube(100.0, 20.0);
    let cam = CameraConfig { fov_deg: 40.0, ..config(32, 32) };
    let pose = CameraPose::looking(Vec3::new(0.0, 0.0, 60.0), -Vec3::Z, Vec3::X);
    let (rgb, depth) = render(&mut Renderer::new(), &model, &pose, &cam);
    let c = 16 * 32 + 16;
    assert_eq!(depth[c], cam.far_mm);
    assert_eq!(&rgb[3 * c..3 * c + 3], &[0, 0, 0]);
}

fn luminance(rgb: &[u8]) -> Vec<f32> {
    rgb.chunks(3).map(|p| 0.2126 * p[0] as f32 + 0.7152 * p[1] as f32 + 0.0722 * p[2] as f32).collect()
}

#[test]
fn near_walls_are_brighter_and_more_light_is_brighter() {
    let model = ColonModel::straight_tube(300.0, 20.0);
    let cam = config(64, 64);
    let pose = CameraPose::new(Vec3::new(0.0, 0.0, 50.0), Quat::IDENTITY);
    let mut r = Renderer::new();
    let (rgb, depth) = render(&mut r, &model, &pose, &cam);
    let lum = luminance(&rgb);
    let mean_where = |f: &dyn Fn(f32) -> bool| {
        let v: Vec<f32> = lum.iter().zip(&depth).filter(|(_, z)| f(**z)).map(|(l, _)| *l).collect();
        assert!(!v.is_empty());
        v.iter().sum::<f32>() / v.len() as f32
    };
    let (near, far) = (mean_where(&|z| z < 40.0), mean_where(&|z| z > 120.0));
    assert!(near > 2.0 * far && near > 60.0, "near {near} far {far}");
    let bright = CameraConfig { light_intensity: 2.0 * cam.light_intensity, ..cam.clone() };
    let (rgb2, depth2) = render(&mut r, &model, &pose, &bright);
    assert_eq!(depth, depth2, "light does not move the geometry");
    let (m1, m2) = (lum.iter().sum::<f32>(), luminance(&rgb2).iter().sum::<f32>());
    assert!(m2 > 1.15 * m1, "{m1} vs {m2}");
}

#[test]
fn rasterizer_is_watertight_on_shared_edges_and_vertices() {
    // A fan around a vertex that sits exactly on a pixel centre, with edges
    // running exactly through rows, columns and diagonals of pixel centres.
    let (w, h) = (16usize, 16usize);
    let c = Vec2::new(8.5, 8.5);
    let rim = [(0.0, 0.0), (8.5, 0.0), (16.0, 0.0), (16.0, 8.5), (16.0, 16.0), (8.5, 16.0), (0.0, 16.0), (0.0, 8.5)];
    let sv = |p: Vec2| ScreenVertex { x: p.x, y: p.y, iz: 0.1 };
    let mut count = vec![0u32; w * h];
    for k in 0..rim.len() {
        let (a, b) = (Vec2::from(rim[k]), Vec2::from(rim[(k + 1) % rim.len()]));
        let mut tri = [sv(c), sv(a), sv(b)];
        if (a - c).perp_dot(b - c) > 0.0 {
            tri.swap(1, 2); // the rasterizer draws negative-area (front) faces
        }
        raster_triangle(tri, None, w, h, true, &mut |px, iz, _| {
            assert!((iz - 0.1).abs() < 1e-6);
            count[px] += 1;
        });
    }
    assert!(count.iter().all(|&n| n == 1), "coverage {count:?}");
}

#[test]
fn back_faces_draw_nothing() {
    let tri = [ScreenVertex { x: 1.0, y: 1.0, iz: 1.0 }, ScreenVertex { x: 9.0, y: 1.0, iz: 1.0 }, ScreenVertex { x: 1.0, y: 9.0, iz: 1.0 }];
    let mut n = 0;
    raster_triangle(tri, None, 10, 10, true, &mut |_, _, _| n += 1);
    assert_eq!(n, 0);
    raster_triangle([tri[0], tri[2], tri[1]], None, 10, 10, true, &mut |_, _, _| n += 1);
    assert!(n > 20);
}

#[test]
fn pose_follows_the_camera_convention() {
    let pose = CameraPose::looking(Vec3::new(1.0, 2.0, 3.0), Vec3::X, Vec3::NEG_Z);
    assert!((pose.forward() - Vec3::X).length() < 1e-6);
    assert!((pose.rotation * Vec3::Y - Vec3::NEG_Z).length() < 1e-6, "image-down follows the hint");
    assert!((pose.rotation * Vec3::X - Vec3::NEG_Y).length() < 1e-6, "right = down × forward");
    let p = Vec3::new(10.0, 0.0, 3.0);
    let c = pose.world_to_camera(p);
    assert!((pose.camera_to_world(c) - p).length() < 1e-5);
    let intr = Intrinsics::from_config(&config(64, 64));
    let [x, y] = intr.project(c).unwrap();
    assert!(x > 32.0 && (y - 32.0).abs() < 1e-3, "a point toward world −Y (image right) lands right of centre: {x} {y}");
    assert!((intr.fx - 32.0 / 50f32.to_radians().tan()).abs() < 1e-4);
}

#[test]
fn built_in_meshes_take_the_ring_grid_fast_path() {
    let model = ColonModel::builtin(ColonModelName::C1);
    assert_eq!(ring_grid(&model.mesh), Some(model.mesh.per_ring));
    let chunks = build_chunks(&model.mesh);
    let gap = 2 * model.mesh.per_ring as u32;
    assert!(chunks.iter().all(|c| c.tri_start % gap == 0 && (c.tri_end % gap == 0 || c.tri_start as usize >= model.mesh.cap_start)));
    let mut scrambled = model.mesh.clone();
    scrambled.indices.swap(0, 5000);
    assert_eq!(ring_grid(&scrambled), None);
    // The generic path renders the same frame as the grid path.
    let scrambled_model = ColonModel { mesh: scrambled.clone(), ..model.clone() };
    let mut unscrambled = scrambled;
    unscrambled.indices.swap(0, 5000);
    let pose = c1_poses(&model)[1].1;
    let cam = config(64, 64);
    let (_, grid) = render(&mut Renderer::new(), &model, &pose, &cam);
    let (_, generic) = render(&mut Renderer::new(), &scrambled_model, &pose, &cam);
    assert_eq!(grid, generic);
}

#[test]
fn raster_weights_agree_with_ray_barycentrics() {
    let model = ColonModel::builtin(ColonModelName::C1);
    let cam = config(64, 64);
    let intr = Intrinsics::from_config(&cam);
    let mut r = Renderer::new();
    let (mut checked, mut clipped) = (0, 0);
    for (_, pose) in c1_poses(&model) {
        render(&mut r, &model, &pose, &cam);
        for px in 0..64 * 64 {
            let id = r.ids[px];
            if id == NO_TRIANGLE {
                continue;
            }
            let [a, b, c] = model.mesh.indices[id as usize];
            let d = intr.ray(px % 64, px / 64);
            let exact = barycentrics(r.verts[a as usize].p, r.verts[b as usize].p, r.verts[c as usize].p, d);
            let [q1, q2] = r.weights[px];
            if q1.is_nan() {
                clipped += 1;
                continue;
            }
            let z = 1.0 / r.inv_z[px];
            let l = interpolation_weights(q1 * z, q2 * z);
            for k in 0..3 {
                assert!((l[k] - exact[k]).abs() < 2e-3, "pixel {px}: {l:?} vs {exact:?}");
            }
            checked += 1;
        }
    }
    assert!(checked > 10_000, "checked {checked}, clipped {clipped}");
}

#[test]
fn near_plane_clipping_is_exact_next_to_the_wall() {
    // 1 mm from the wall, looking down the tube with a wide lens: the wall
    // triangles beside the camera cross the near plane and are clipped.
    let model = ColonModel::straight_tube(300.0, 20.0);
    let poly = tube_polygon(&model, 20.0);
    let cam = CameraConfig { fov_deg: 140.0, near_mm: 0.5, ..config(64, 64) };
    let intr = Intrinsics::from_config(&cam);
    let origin = Vec3::new(18.9, 0.0, 50.0);
    let pose = CameraPose::looking(origin, Vec3::Z, Vec3::Y);
    let mut r = Renderer::new();
    let (_, depth) = render(&mut r, &model, &pose, &cam);
    let (mut good, mut clipped, mut worst) = (0, 0, 0.0f64);
    for j in 0..64 {
        for i in 0..64 {
            let w = pose.rotation * intr.ray(i, j);
            let t = polygon_hit(DVec2::new(origin.x as f64, 0.0), DVec2::new(w.x as f64, w.y as f64), &poly);
            let t = t.min((300.0 - origin.z as f64) / w.z as f64).min(cam.far_mm as f64);
            // Wall nearer than the near plane is clipped away: the ray then sees nothing.
            let t = if t < cam.near_mm as f64 { cam.far_mm as f64 } else { t };
            let err = (depth[j * 64 + i] as f64 - t).abs() / t;
            worst = worst.max(err);
            good += usize::from(err < 0.01);
            clipped += usize::from(r.ids[j * 64 + i] != NO_TRIANGLE && r.weights[j * 64 + i][0].is_nan());
        }
    }
    assert!(clipped > 20, "only {clipped} pixels from clipped triangles");
    assert!(good >= 64 * 64 * 99 / 100, "{good} good pixels, worst {worst}");
}

#[test]
fn simd_paths_match_the_scalar_reference_bitwise() {
    let model = ColonModel::builtin(ColonModelName::C1);
    let mesh = &model.mesh;
    let soa = VertexSoa::of(&mesh.vertices);
    let cam = config(64, 64);
    let n = mesh.vertices.len();
    let mut r = Renderer::new();
    for (_, pose) in c1_poses(&model) {
        render(&mut r, &model, &pose, &cam);
        let view = validate(&pose, &cam, 3 * 64 * 64, 64 * 64).unwrap();
        // Transform: every vertex through each level's path vs one by one.
        let (mut verts, mut spans) = (vec![CamVertex::default(); n], vec![PixelSpan::default(); n]);
        for level in SimdLevel::available() {
            // An odd start so blocks and tails both occur.
            transform_range(&soa, (3, n as u32), &view, &mut verts, &mut spans, level);
            for k in 3..n {
                let (v, s) = transform_vertex(soa.x[k], soa.y[k], soa.z[k], &view);
                let bits = |v: &CamVertex| [v.p.x, v.p.y, v.p.z, v.sx, v.sy, v.iz].map(f32::to_bits);
                assert_eq!(bits(&verts[k]), bits(&v), "vertex {k} {level:?}");
                assert_eq!(spans[k], s, "span {k} {level:?}");
            }
        }
        // Quad rejection masks vs the per-quad test.
        let p = mesh.per_ring;
        for i in 0..mesh.ring_s.len() - 1 {
            let (a, b) = (&spans[i * p..(i + 1) * p], &spans[(i + 1) * p..(i + 2) * p]);
            let mask = quad_hit_mask(a, b, 0, p, 64, 64, true);
            for j in 0..p {
                assert_eq!(mask >> j & 1 == 1, quad_hits(a, b, j, 64, 64), "ring {i} quad {j}");
            }
        }
    }
    // Pixel loop: SIMD rows vs scalar rows on the triangles of a fan.
    let sv = |x: f32, y: f32, iz: f32| ScreenVertex { x, y, iz };
    for (k, tri) in [[sv(2.5, 1.0, 0.1), sv(1.0, 14.5, 0.2), sv(13.7, 9.2, 0.05)], [sv(0.5, 0.5, 0.3), sv(0.5, 15.5, 0.3), sv(15.5, 0.5, 0.1)]].into_iter().enumerate() {
        let mut simd = Vec::new();
        raster_triangle(tri, None, 16, 16, true, &mut |px, iz, q| simd.push((px, iz.to_bits(), q.map(f32::to_bits))));
        let (a, b, c) = (tri[0], tri[2], tri[1]);
        let area = -((tri[1].x - tri[0].x) * (tri[2].y - tri[0].y) - (tri[1].y - tri[0].y) * (tri[2].x - tri[0].x));
        assert!(area > 0.0, "triangle {k} must be front-facing");
        let inv = 1.0 / area;
        let mut scalar = Vec::new();
        let bounds = pixel_bounds(&[a, b, c], 16, 16).unwrap();
        raster_rows([Edge::new(b, c), Edge::new(c, a), Edge::new(a, b)], [a.iz * inv, b.iz * inv, c.iz * inv], bounds, 16, &mut |px, iz, q| {
            scalar.push((px, iz.to_bits(), q.map(f32::to_bits)))
        });
        assert!(simd.len() > 20);
        assert_eq!(simd, scalar, "triangle {k}");
    }
}

#[test]
fn simd_shading_matches_the_scalar_reference_bitwise() {
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let mut shaded = 0;
    for name in [ColonModelName::C0, ColonModelName::C1] {
        let model = ColonModel::builtin(name);
        let base = config(64, 64);
        let cams = [
            base.clone(),
            config(61, 47),
            CameraConfig { specular: 0.9, shininess: 3.0, vignetting: 0.6, light_intensity: 3.0, ..config(128, 128) },
            CameraConfig { specular: 0.5, shininess: 0.0, near_mm: 4.0, ..config(33, 30) },
        ];
        let mut poses: Vec<CameraPose> = c1_poses(&model).into_iter().map(|(_, p)| p).collect();
        for f in [0.2, 0.5, 0.8] {
            let fr = model.frame_at(f * model.length());
            poses.push(CameraPose::looking(fr.pos, fr.tangent, fr.normal));
        }
        let mut r = Renderer::new();
        for cam in &cams {
            for pose in &poses {
                render(&mut r, &model, pose, cam);
                let n = cam.width as usize * cam.height as usize;
                let view = validate(pose, cam, 3 * n, n).unwrap();
                let sh = Shading::new(cam, &r.srgb);
                let g = GBuffer { inv_z: &r.inv_z, ids: &r.ids, weights: &r.weights };
                let f = ShadeInputs { mesh: &model.mesh, texture: &model.texture, verts: &r.verts, g, view: &view, sh: &sh, pixels: &r.pixels };
                let (mut rgb, mut depth) = (vec![7u8; 3 * n], vec![-1f32; n]);
                shade_scalar(&f, &mut rgb, &mut depth);
                for level in SimdLevel::available() {
                    let (mut rgb2, mut depth2) = (vec![9u8; 3 * n], vec![-2f32; n]);
                    shade(&f, level, &mut rgb2, &mut depth2);
                    assert_eq!(rgb, rgb2, "{name:?} {}x{} {level:?}", cam.width, cam.height);
                    assert_eq!(bits(&depth), bits(&depth2), "{name:?} {}x{} {level:?}", cam.width, cam.height);
                }
                shaded += r.ids[..n].iter().filter(|&&id| id != NO_TRIANGLE).count();
            }
        }
    }
    assert!(shaded > 100_000, "{shaded}");
}

#[test]
fn one_pixel_triangles_match_the_scalar_rows_bitwise() {
    let mut next = crate::test_rng::unit_floats(0x2545_f491_4f6c_dd1du64);
    let mut hits = 0;
    for _ in 0..20_000 {
        let (cx, cy) = (3.0 + 4.0 * next(), 3.0 + 4.0 * next());
        let v = |r: &mut dyn FnMut() -> f32| ScreenVertex { x: cx + 1.2 * (r() - 0.5), y: cy + 1.2 * (r() - 0.5), iz: 0.01 + r() };
        let tri = [v(&mut next), v(&mut next), v(&mut next)];
        let Some(bounds) = pixel_bounds(&tri, 10, 10) else { continue };
        if bounds[0] != bounds[2] || bounds[1] != bounds[3] {
            continue;
        }
        let mut fast = Vec::new();
        raster_triangle(tri, Some(bounds), 10, 10, true, &mut |px, iz, q| fast.push((px, iz.to_bits(), q.map(f32::to_bits))));
        let area = (tri[1].x - tri[0].x) * (tri[2].y - tri[0].y) - (tri[1].y - tri[0].y) * (tri[2].x - tri[0].x);
        let mut reference = Vec::new();
        if area < 0.0 {
            let (a, b, c) = (tri[0], tri[2], tri[1]);
            let inv = 1.0 / -area;
            raster_rows([Edge::new(b, c), Edge::new(c, a), Edge::new(a, b)], [a.iz * inv, b.iz * inv, c.iz * inv], bounds, 10, &mut |px, iz, q| {
                reference.push((px, iz.to_bits(), q.map(f32::to_bits)))
            });
        }
        hits += fast.len();
        assert_eq!(fast, reference, "{tri:?}");
    }
    assert!(hits > 500, "{hits}");
}

#[test]
fn far_chunks_take_coarse_levels_without_cracks() {
    // A straight tube: coarse levels are exact, so far chunks use them and
    // every pixel still sees the wall or the cap at the analytic depth.
    let model = ColonModel::straight_tube(300.0, 20.0);
    let chunks = build_chunks(&model.mesh);
    assert!(chunks.iter().filter(|c| c.lod.is_some()).count() > 40);
    let cam = config(64, 64);
    let pose = CameraPose::new(Vec3::new(0.0, 0.0, 10.0), Quat::IDENTITY);
    let mut r = Renderer::new();
    let (_, depth) = render(&mut r, &model, &pose, &cam);
    let view = validate(&pose, &cam, 3 * 64 * 64, 64 * 64).unwrap();
    let mut visible = Vec::new();
    cull(&chunks, &view, &mut visible);
    choose_lod(&chunks, &view, model.mesh.per_ring, &mut visible);
    assert!(visible.iter().any(|v| v.step == 4), "no far chunk took the coarsest level");
    assert!(depth.iter().all(|&z| z > 0.5 && z <= 290.0 + 0.01), "a pixel escapes the tube");
    let coarse = r.weights.iter().filter(|w| w[0].is_nan() && w[1] > 1.0).count();
    assert!(coarse > 20, "only {coarse} coarse pixels");
    assert!((depth[32 * 64 + 32] - 290.0).abs() < 2.9);
}

#[test]
fn fast_pow_is_close_to_powf() {
    for k in 1..=200 {
        let x = k as f32 / 200.0;
        for y in [1.0f32, 7.5, 40.0, 300.0] {
            let (a, b) = (fast_pow(x, y), x.powf(y));
            // The log2 error is amplified by y: relative error ≈ y · 1e-6.
            assert!((a - b).abs() <= (1e-4 + 2e-6 * y) * b + 1e-30, "{x}^{y}: {a} vs {b}");
        }
    }
    assert_eq!(fast_pow(0.0, 40.0), 0.0);
}

#[test]
fn every_simd_level_renders_the_scalar_frames_bitwise() {
    let levels = SimdLevel::available();
    println!("levels on this machine: {levels:?}");
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let mut frames = 0;
    for name in [ColonModelName::C0, ColonModelName::C1, ColonModelName::C2] {
        let model = ColonModel::builtin(name);
        let mut poses: Vec<CameraPose> = c1_poses(&model).into_iter().map(|(_, p)| p).collect();
        for f in [0.05, 0.2, 0.5, 0.8, 0.97] {
            let fr = model.frame_at(f * model.length());
            poses.push(CameraPose::looking(fr.pos, fr.tangent, fr.normal));
            poses.push(CameraPose::looking(fr.point_at(0.8 * model.local_radius(fr.s), 0.7), fr.normal, fr.tangent));
        }
        for cam in [config(64, 64), config(61, 47), CameraConfig { fov_deg: 140.0, near_mm: 0.5, ..config(96, 80) }] {
            let mut reference = Renderer::new();
            assert!(reference.set_simd(SimdLevel::Scalar));
            for pose in &poses {
                let (rgb, depth) = render(&mut reference, &model, pose, &cam);
                for &level in &levels {
                    let mut r = Renderer::new();
                    assert!(r.set_simd(level));
                    let (rgb2, depth2) = render(&mut r, &model, pose, &cam);
                    assert_eq!(rgb, rgb2, "{name:?} {}x{} {level:?}", cam.width, cam.height);
                    assert_eq!(bits(&depth), bits(&depth2), "{name:?} {}x{} {level:?}", cam.width, cam.height);
                }
                frames += 1;
            }
        }
    }
    assert!(frames > 60, "{frames}");
}

#[test]
fn depth_only_frames_have_the_full_frames_depth_bitwise_at_every_level() {
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let mut frames = 0;
    for name in [ColonModelName::C0, ColonModelName::C1, ColonModelName::C2] {
        let model = ColonModel::builtin(name);
        let poses = pinned_poses(&model);
        for cam in [config(64, 64), config(61, 47), CameraConfig { fov_deg: 140.0, near_mm: 0.5, ..config(96, 80) }] {
            for level in SimdLevel::available() {
                let (mut full, mut depth_only) = (Renderer::new(), Renderer::new());
                assert!(full.set_simd(level) && depth_only.set_simd(level));
                for (k, pose) in poses.iter().enumerate() {
                    let (_, depth) = render(&mut full, &model, pose, &cam);
                    // Poison the buffer: every value must be written.
                    let mut d = vec![f32::NAN; depth.len()];
                    depth_only.render_depth(&model, pose, &cam, &mut d).expect("render_depth");
                    assert_eq!(bits(&depth), bits(&d), "{name:?} {}x{} {level:?} pose {k}", cam.width, cam.height);
                    // A full frame in between leaves the next depth-only one unchanged (history-free).
                    if k % 3 == 0 {
                        let _ = render(&mut depth_only, &model, &poses[poses.len() - 1 - k], &cam);
                    }
                    frames += 1;
                }
            }
        }
    }
    assert!(frames >= 3 * 3 * 14, "{frames}");
    // The same typed errors as `render`, leaving the buffer untouched.
    let model = ColonModel::builtin(ColonModelName::C0);
    let pose = pinned_poses(&model)[0];
    let mut r = Renderer::new();
    let mut short = vec![7.0f32; 10];
    assert_eq!(r.render_depth(&model, &pose, &config(8, 8), &mut short), Err(RenderError::DepthBufferSize { expected: 64, got: 10 }));
    assert!(short.iter().all(|&v| v == 7.0));
    let bad = CameraConfig { fov_deg: 190.0, ..config(8, 8) };
    assert!(matches!(r.render_depth(&model, &pose, &bad, &mut vec![0.0; 64]), Err(RenderError::InvalidCamera(_))));
}

/// FNV-1a (64 bit) of a frame's RGB bytes followed by its depth bits
/// (little-endian): a stable fingerprint for the pinned-hash test.
fn frame_hash(rgb: &[u8], depth: &[f32]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for &b in rgb.iter().chain(depth.iter().flat_map(|d| d.to_bits().to_le_bytes()).collect::<Vec<_>>().iter()) {
        h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The poses of the pinned-hash test on `model`: [`c1_poses`], then on and
/// off the centerline at 5 / 20 / 50 / 80 / 97 % of its length.
fn pinned_poses(model: &ColonModel) -> Vec<CameraPose> {
    let mut poses: Vec<CameraPose> = c1_poses(model).into_iter().map(|(_, p)| p).collect();
    for f in [0.05, 0.2, 0.5, 0.8, 0.97] {
        let fr = model.frame_at(f * model.length());
        poses.push(CameraPose::looking(fr.pos, fr.tangent, fr.normal));
        poses.push(CameraPose::looking(fr.point_at(0.8 * model.local_radius(fr.s), 0.7), fr.normal, fr.tangent));
    }
    poses
}

/// Frames pinned to the hashes the renderer gave at main 38d231a (before the
/// camera-speed work), at every SIMD level: C0 / C1 / C2 × 14 poses × 4
/// cameras, one combined hash per model × camera. Any change of a single RGB
/// byte or depth bit of any of these 168 frames fails it.
#[test]
fn frames_match_the_pinned_hashes_at_every_level() {
    let cams = [config(64, 64), config(61, 47), CameraConfig { fov_deg: 140.0, near_mm: 0.5, ..config(96, 80) }, config(128, 128)];
    let mut got = Vec::new();
    for level in SimdLevel::available() {
        let mut hashes = Vec::new();
        for name in [ColonModelName::C0, ColonModelName::C1, ColonModelName::C2] {
            let model = ColonModel::builtin(name);
            let poses = pinned_poses(&model);
            for cam in &cams {
                let mut r = Renderer::new();
                assert!(r.set_simd(level));
                let mut h = 0u64;
                for pose in &poses {
                    let (rgb, depth) = render(&mut r, &model, pose, cam);
                    h = h.rotate_left(7) ^ frame_hash(&rgb, &depth);
                }
                hashes.push(format!("{h:016x}"));
            }
        }
        println!("{level:?}: {hashes:?}");
        got.push((level, hashes));
    }
    let pinned: [&str; 12] = PINNED_FRAME_HASHES;
    for (level, hashes) in got {
        assert_eq!(hashes, pinned, "{level:?}");
    }
}

/// Filled in from main 38d231a's renderer (see the test above).
const PINNED_FRAME_HASHES: [&str; 12] = [
    "9205a8faa8da9a26",
    "6f94644aea098e88",
    "68345de59d028a7d",
    "66129c5a698b9ab1",
    "336e2924d078c49b",
    "449404200d57e7be",
    "f4c6b5c4b8dc6b48",
    "211aa5047cac7595",
    "1b2d93ca8b41f6d3",
    "a70fd3fe7d6e62fa",
    "454bc50fa6aa9d55",
    "eb215341b744eb0d",
];

/// Probe for instruction counts (`valgrind --tool=callgrind`): renders the 6
/// bench poses (C0 / C1 at 20 / 50 / 80 % of the centerline, 64×64)
/// `CAMERA_PROBE_ROUNDS` times (default 20) at `CAMERA_PROBE_LEVEL` (`scalar`,
/// `sse2`, `avx2`, `avx512`; default the widest), after one warm-up round,
/// each frame full and then depth-only; prints both times and their
/// difference (the shading stage).
#[test]
#[ignore]
fn camera_probe() {
    let rounds: usize = std::env::var("CAMERA_PROBE_ROUNDS").ok().and_then(|s| s.parse().ok()).unwrap_or(20);
    let level = match std::env::var("CAMERA_PROBE_LEVEL").as_deref() {
        Ok("scalar") => SimdLevel::Scalar,
        Ok("sse2") => SimdLevel::Sse2,
        Ok("avx2") => SimdLevel::Avx2,
        Ok("avx512") => SimdLevel::Avx512,
        _ => SimdLevel::detect(),
    };
    let cam = config(64, 64);
    let models = [ColonModel::builtin(ColonModelName::C0), ColonModel::builtin(ColonModelName::C1)];
    let poses: Vec<(usize, CameraPose)> = models
        .iter()
        .enumerate()
        .flat_map(|(m, model)| {
            [0.2, 0.5, 0.8].map(|f| {
                let fr = model.frame_at(f * model.length());
                (m, CameraPose::looking(fr.pos, fr.tangent, fr.normal))
            })
        })
        .collect();
    let mut r = Renderer::with_capacity(64, 64);
    assert!(r.set_simd(level));
    let (mut rgb, mut depth) = (vec![0u8; 3 * 64 * 64], vec![0f32; 64 * 64]);
    let mut hashes = Vec::new();
    for &(m, pose) in &poses {
        r.render(&models[m], &pose, &cam, &mut rgb, &mut depth).unwrap();
        hashes.push(format!("{:016x}", frame_hash(&rgb, &depth)));
    }
    // Full and depth-only frames interleaved pose by pose, so the VM's drift
    // hits both alike: their difference is the shading stage's time.
    let (mut full_s, mut depth_s) = (0.0f64, 0.0f64);
    for _ in 0..rounds {
        for &(m, pose) in &poses {
            let t0 = std::time::Instant::now();
            r.render(&models[m], &pose, &cam, &mut rgb, &mut depth).unwrap();
            let t1 = std::time::Instant::now();
            r.render_depth(&models[m], &pose, &cam, &mut depth).unwrap();
            full_s += (t1 - t0).as_secs_f64();
            depth_s += t1.elapsed().as_secs_f64();
        }
    }
    let frames = (rounds * poses.len()) as f64;
    let (full, depth_only) = (full_s * 1e6 / frames, depth_s * 1e6 / frames);
    println!(
        "probe {level:?}: {frames} frames, {full:.1} µs/frame (wall), depth-only {depth_only:.1} µs/frame, shading {:.1} µs/frame, hashes {hashes:?}",
        full - depth_only
    );
}

/// Every `f32` of interest for the conversion rewrites: special values,
/// the limits of `i32` / `u32`, the texture and table sizes, and a sweep.
fn conversion_inputs() -> Vec<f32> {
    let mut v = vec![f32::NAN, -f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 0.0, -0.0, f32::MIN_POSITIVE, -f32::MIN_POSITIVE, f32::MAX, f32::MIN, f32::EPSILON];
    for base in [1.0f32, 2.0, 255.0, 256.0, 1023.0, 1024.0, 4095.0, 4096.0, 8388608.0, 16777216.0, 2147483520.0, 2147483648.0, 4294967040.0, 4294967296.0] {
        for x in [base, -base] {
            v.extend([x, f32::from_bits(x.to_bits() + 1), f32::from_bits(x.to_bits() - 1), x + 0.5, x - 0.5]);
        }
    }
    let mut r = 0x9e37_79b9_7f4a_7c15u64;
    for _ in 0..200_000 {
        r ^= r << 13;
        r ^= r >> 7;
        r ^= r << 17;
        v.push(f32::from_bits((r >> 32) as u32));
        v.push(((r & 0xffff) as f32 - 20_000.0) / 7.0);
    }
    v
}

#[test]
fn lane_conversions_equal_the_saturating_casts_bitwise() {
    use crate::sim::texture::{floor, floor_lanes, index_lanes, saturating_i32};
    for x in conversion_inputs() {
        assert_eq!(saturating_i32(x), x as i32, "{x:e}");
        assert_eq!(floor_lanes(x).to_bits(), floor(x).to_bits(), "{x:e}");
        for max in [0usize, 1, 255, 511, 1023, 4095] {
            assert_eq!(index_lanes(x, max), (x as u32 as usize).min(max), "{x:e} {max}");
        }
        assert_eq!(table_index(x), (x as u32).min(SRGB_LUT as u32 - 1), "{x:e}");
        for n in [1usize, 47, 64, 128, 4096] {
            assert_eq!(centre_range_lanes(x, n), centre_range(x, n), "{x:e} {n}");
        }
    }
    assert_eq!(srgb_table()[0], 0, "shade_block reads entry 0 for unlit lanes");
}

#[test]
fn sse2_triangle_bounds_equal_the_scalar_bounds() {
    let mut r = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        r ^= r << 13;
        r ^= r >> 7;
        r ^= r << 17;
        r
    };
    let mut hits = 0;
    for k in 0..300_000 {
        let mut span = || {
            let v = next();
            if v % 13 == 0 {
                return PixelSpan { x_lo: i16::MIN, x_hi: i16::MAX, y_lo: i16::MIN, y_hi: i16::MAX };
            }
            let c = |b: u64| ((v >> b) % 90) as i16 - 10;
            let (x, y) = (c(8), c(24));
            PixelSpan { x_lo: x, x_hi: x - ((v >> 40) % 2) as i16, y_lo: y, y_hi: y - ((v >> 41) % 2) as i16 }
        };
        let s = [span(), span(), span()];
        let (w, h) = [(64, 64), (61, 47), (1, 1), (80, 3)][k % 4];
        let reference = PixelSpan::bounds(s, w, h).map(|b| b.map(|v| v as u32));
        hits += usize::from(reference.is_some());
        assert_eq!(PixelSpan::bounds_u32(s, w, h, true), reference, "{s:?} {w}x{h}");
        assert_eq!(PixelSpan::bounds_u32(s, w, h, false), reference);
    }
    assert!(hits > 10_000, "{hits}");
}

/// Candidates are dropped before the rasterizer only when all three
/// vertices are behind the near plane (`z < near`), the case
/// `draw_triangle` draws nothing for: a vertex on the plane, a straddling
/// triangle or a NaN depth keeps the triangle.
#[test]
fn only_triangles_entirely_behind_the_near_plane_are_dropped_early() {
    let near = 0.5;
    let at = |z: f32| CamVertex { p: Vec3::new(0.0, 0.0, z), sx: 0.0, sy: 0.0, iz: 1.0 / z };
    let verts = [at(0.1), at(0.2), at(0.49), at(0.5), at(30.0), at(f32::NAN), at(-3.0)];
    assert!(entirely_behind([0, 1, 2], &verts, near));
    assert!(entirely_behind([0, 6, 2], &verts, near), "behind the camera is behind the plane");
    assert!(!entirely_behind([0, 1, 3], &verts, near), "a vertex on the plane is in front of it");
    assert!(!entirely_behind([0, 1, 4], &verts, near), "straddling triangles are clipped, not dropped");
    assert!(!entirely_behind([0, 1, 5], &verts, near), "NaN depth is not behind");
    assert!(!entirely_behind([3, 4, 4], &verts, near));
}
