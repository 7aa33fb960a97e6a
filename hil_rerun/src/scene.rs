//! The 3D scene: what is drawn, logged once (static geometry), then moved per batch.
//!
//! The robot's links are logged flat, `/scene/<robot>/links/<link>`, each with its world
//! pose per tick (forward kinematics from the recorded `<joint>.angle` plant outputs), so that
//! points and arrows in world coordinates (tip paths, the soil force) need no frame tree.
//! Geometry comes from the URDF's `<visual>` primitives (box, cylinder, sphere, capsule; a mesh
//! is drawn from its file when rerun can read it). The cylinders are drawn between their pins,
//! barrel from the base pin and rod from the rod pin, the barrel coloured by the cap pressure.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rerun::RecordingStream;

use crate::kinematics::{CylinderKinematics, CylinderMount, Tree, isometry};
use crate::logger::sim_time;
use crate::{Error, paths};

/// One body's pose per sample, as rerun logs it.
type PoseTrack = Vec<(Point3<f64>, UnitQuaternion<f64>)>;

/// What to draw.
#[derive(Debug, Clone, Default)]
pub enum Scene {
    /// Nothing: time series only.
    #[default]
    None,
    /// A URDF robot with its cylinders.
    Robot(Box<RobotScene>),
    /// The bench cylinder as a vertical rig.
    BenchRig(BenchRig),
}

/// A robot from its URDF.
#[derive(Debug, Clone)]
pub struct RobotScene {
    /// The parsed URDF.
    pub robot: urdf_rs::Robot,
    /// Its cylinders (may be empty).
    pub cylinders: Vec<CylinderMount>,
    /// Link whose origin is the tool tip (the bucket's cutting edge), for the tip paths.
    pub tip_link: Option<String>,
    /// The ground, if the plant has one.
    pub ground: Option<Ground>,
    /// Cap pressure at which the barrel's colour saturates (the supply pressure), Pa.
    pub pressure_full_scale_pa: f64,
}

/// A flat ground surface with a digging zone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ground {
    /// Height of the surface, m (world z).
    pub height: f64,
    /// World x range of the digging zone, m.
    pub dig_zone: [f64; 2],
}

/// The bench cylinder's dimensions, m, and the pressure that saturates its colour, Pa.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchRig {
    /// Bore.
    pub piston_diameter: f64,
    /// Rod diameter.
    pub rod_diameter: f64,
    /// Stroke.
    pub stroke: f64,
    /// Full-scale pressure (the supply pressure).
    pub pressure_full_scale_pa: f64,
}

/// Colour of a pressure: blue at 0, red at full scale.
fn pressure_color(p_pa: f64, full_scale_pa: f64) -> rerun::Color {
    let x = (p_pa / full_scale_pa).clamp(0.0, 1.0);
    rerun::Color::from_unmultiplied_rgba(
        (40.0 + 215.0 * x) as u8,
        60,
        (255.0 - 215.0 * x) as u8,
        230,
    )
}

fn f32x3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn quat(q: &UnitQuaternion<f64>) -> rerun::Quaternion {
    let c = q.coords; // (i, j, k, w)
    rerun::Quaternion::from_xyzw([c.x as f32, c.y as f32, c.z as f32, c.w as f32])
}

/// The rotation taking +z (the axis of rerun's cylinders) to `dir`.
fn z_to(dir: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::z(), dir).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

/// Per-tick values the scene needs from a batch, by column.
pub(crate) struct SceneColumns<'a> {
    /// The batch's times.
    pub t_s: &'a [f64],
    /// Column by name: one value per tick of the batch, if the run has it.
    pub column: &'a dyn Fn(&str) -> Option<Vec<f64>>,
    /// The run's first cylinder (the bench rig draws it).
    pub first_cylinder: Option<&'a str>,
}

/// The scene's state between batches.
pub(crate) enum SceneLogger {
    None,
    Robot(Box<RobotLogger>),
    BenchRig(BenchRig),
}

pub(crate) struct RobotLogger {
    root: String,
    tree: Tree,
    cylinders: Vec<CylinderKinematics>,
    tip: Option<usize>,
    full_scale: f64,
    /// Tip positions so far, for the paths logged at the end.
    tip_actual: Vec<[f32; 3]>,
    tip_reference: Vec<[f32; 3]>,
    /// The poses of links no recorded joint moves are logged (once).
    static_done: bool,
}

impl SceneLogger {
    /// Logs the static part of `scene`.
    pub(crate) fn new(rec: &RecordingStream, scene: &Scene) -> Result<SceneLogger, Error> {
        rec.log_static(paths::SCENE, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        Ok(match scene {
            Scene::None => SceneLogger::None,
            Scene::BenchRig(rig) => {
                log_rig_static(rec, rig)?;
                SceneLogger::BenchRig(*rig)
            }
            Scene::Robot(r) => SceneLogger::Robot(Box::new(RobotLogger::new(rec, r)?)),
        })
    }

    pub(crate) fn log(
        &mut self,
        rec: &RecordingStream,
        cols: &SceneColumns<'_>,
    ) -> Result<(), Error> {
        match self {
            SceneLogger::None => Ok(()),
            SceneLogger::BenchRig(rig) => log_rig(rec, rig, cols),
            SceneLogger::Robot(r) => r.log(rec, cols),
        }
    }

    /// The tip paths, when the run is over.
    pub(crate) fn finish(&mut self, rec: &RecordingStream) -> Result<(), Error> {
        if let SceneLogger::Robot(r) = self {
            for (leaf, points, color) in [
                (
                    "actual_path",
                    &r.tip_actual,
                    rerun::Color::from_rgb(255, 200, 0),
                ),
                (
                    "reference_path",
                    &r.tip_reference,
                    rerun::Color::from_rgb(0, 200, 255),
                ),
            ] {
                if points.len() > 1 {
                    rec.log_static(
                        format!("{}/tip/{leaf}", r.root),
                        &rerun::LineStrips3D::new([points.clone()])
                            .with_colors([color])
                            .with_radii([0.005]),
                    )?;
                }
            }
        }
        Ok(())
    }
}

impl RobotLogger {
    fn new(rec: &RecordingStream, scene: &RobotScene) -> Result<RobotLogger, Error> {
        let tree = Tree::new(&scene.robot)?;
        let root = format!("{}/{}", paths::SCENE, scene.robot.name);
        let materials: Vec<(&str, [f32; 4])> = scene
            .robot
            .materials
            .iter()
            .filter_map(|m| {
                m.color
                    .as_ref()
                    .map(|c| (m.name.as_str(), c.rgba.0.map(|x| x as f32)))
            })
            .collect();
        for link in &scene.robot.links {
            for (i, visual) in link.visual.iter().enumerate() {
                let path = format!("{root}/links/{}/visual/{i}", link.name);
                let pose = isometry(&visual.origin);
                rec.log_static(
                    path.as_str(),
                    &rerun::Transform3D::from_translation_rotation(
                        f32x3(&pose.translation.vector),
                        quat(&pose.rotation),
                    ),
                )?;
                let rgba = visual.material.as_ref().and_then(|m| {
                    m.color
                        .as_ref()
                        .map(|c| c.rgba.0.map(|x| x as f32))
                        .or_else(|| {
                            materials
                                .iter()
                                .find(|(n, _)| *n == m.name)
                                .map(|(_, c)| *c)
                        })
                });
                let color = rerun::Color::from_unmultiplied_rgba(
                    (rgba.map_or(0.8, |c| c[0]) * 255.0) as u8,
                    (rgba.map_or(0.6, |c| c[1]) * 255.0) as u8,
                    (rgba.map_or(0.1, |c| c[2]) * 255.0) as u8,
                    (rgba.map_or(1.0, |c| c[3]) * 255.0) as u8,
                );
                match &visual.geometry {
                    urdf_rs::Geometry::Box { size } => {
                        let s = size.0.map(|x| x as f32 / 2.0);
                        rec.log_static(
                            path,
                            &rerun::Boxes3D::from_half_sizes([s])
                                .with_colors([color])
                                .with_fill_mode(rerun::FillMode::Solid),
                        )?
                    }
                    urdf_rs::Geometry::Cylinder { radius, length }
                    | urdf_rs::Geometry::Capsule { radius, length } => rec.log_static(
                        path,
                        &rerun::Cylinders3D::from_lengths_and_radii(
                            [*length as f32],
                            [*radius as f32],
                        )
                        .with_colors([color])
                        .with_fill_mode(rerun::FillMode::Solid),
                    )?,
                    urdf_rs::Geometry::Sphere { radius } => rec.log_static(
                        path,
                        &rerun::Ellipsoids3D::from_radii([*radius as f32])
                            .with_colors([color])
                            .with_fill_mode(rerun::FillMode::Solid),
                    )?,
                    urdf_rs::Geometry::Mesh { filename, .. } => {
                        // Best effort: a mesh rerun cannot read is left out, the rest is drawn.
                        if let Ok(asset) =
                            rerun::Asset3D::from_file_path(filename.trim_start_matches("file://"))
                        {
                            rec.log_static(path, &asset)?;
                        }
                    }
                }
            }
        }
        if let Some(g) = scene.ground {
            rec.log_static(
                paths::GROUND,
                &rerun::Boxes3D::from_centers_and_half_sizes(
                    [[1.5, 0.0, g.height as f32 - 0.01]],
                    [[4.5, 2.5, 0.01]],
                )
                .with_colors([rerun::Color::from_unmultiplied_rgba(120, 100, 70, 120)]),
            )?;
            let [x0, x1] = g.dig_zone;
            rec.log_static(
                format!("{}/dig_zone", paths::GROUND),
                &rerun::Boxes3D::from_centers_and_half_sizes(
                    [[((x0 + x1) / 2.0) as f32, 0.0, g.height as f32 - 0.005]],
                    [[((x1 - x0) / 2.0) as f32, 1.0, 0.012]],
                )
                .with_colors([rerun::Color::from_unmultiplied_rgba(160, 120, 60, 160)])
                .with_labels(["dig zone"]),
            )?;
        }
        let cylinders = scene
            .cylinders
            .iter()
            .map(|m| CylinderKinematics::new(&tree, m))
            .collect::<Result<Vec<_>, _>>()?;
        for c in &cylinders {
            let m = &c.mount;
            rec.log_static(
                format!("{root}/cylinders/{}/barrel", m.name),
                &rerun::Cylinders3D::from_lengths_and_radii(
                    [(m.closed_length - 0.05).max(0.05) as f32],
                    [m.bore as f32 / 2.0 + 0.012],
                )
                .with_fill_mode(rerun::FillMode::Solid)
                .with_labels([m.name.clone()]),
            )?;
            rec.log_static(
                format!("{root}/cylinders/{}/rod", m.name),
                &rerun::Cylinders3D::from_lengths_and_radii(
                    [m.stroke as f32 + 0.05],
                    [m.rod_diameter as f32 / 2.0],
                )
                .with_fill_mode(rerun::FillMode::Solid)
                .with_colors([rerun::Color::from_rgb(210, 210, 220)]),
            )?;
        }
        let tip = scene.tip_link.as_deref().and_then(|l| tree.link(l));
        if tip.is_some() {
            rec.log_static(
                format!("{root}/tip/actual"),
                &rerun::Points3D::update_fields()
                    .with_radii([0.03])
                    .with_colors([rerun::Color::from_rgb(255, 200, 0)]),
            )?;
            rec.log_static(
                format!("{root}/tip/reference"),
                &rerun::Points3D::update_fields()
                    .with_radii([0.03])
                    .with_colors([rerun::Color::from_rgb(0, 200, 255)]),
            )?;
        }
        Ok(RobotLogger {
            root,
            tree,
            cylinders,
            tip,
            full_scale: scene.pressure_full_scale_pa,
            tip_actual: Vec::new(),
            tip_reference: Vec::new(),
            static_done: false,
        })
    }

    fn log(&mut self, rec: &RecordingStream, cols: &SceneColumns<'_>) -> Result<(), Error> {
        let n = cols.t_s.len();
        if n == 0 {
            return Ok(());
        }
        let time = [sim_time(cols.t_s)];
        let joints: Vec<(String, Vec<f64>)> = self
            .tree
            .links
            .iter()
            .filter_map(|l| l.joint.clone())
            .filter_map(|j| (cols.column)(&format!("{j}.angle")).map(|v| (j, v)))
            .collect();
        let angle = |joints: &[(String, Vec<f64>)], k: usize, name: &str| {
            joints.iter().find(|(j, _)| j == name).map(|(_, v)| v[k])
        };
        // Reference joint angles from the cylinders' reference positions.
        let reference: Vec<(String, Vec<f64>)> = self
            .cylinders
            .iter()
            .filter_map(|c| {
                (cols.column)(&format!("{}_ref_m", c.mount.name)).map(|x| {
                    (
                        c.joint.clone(),
                        x.iter().map(|&x| c.joint_angle(x)).collect(),
                    )
                })
            })
            .collect();
        let mut poses = Vec::new();
        let mut ref_poses = Vec::new();
        let mut link_poses: Vec<Vec<Isometry3<f64>>> =
            vec![Vec::with_capacity(n); self.tree.links.len()];
        // Per cylinder, the (position, orientation) track of its barrel and of its rod.
        let mut cyl: Vec<[PoseTrack; 2]> =
            vec![[Vec::with_capacity(n), Vec::with_capacity(n)]; self.cylinders.len()];
        let (mut tip_a, mut tip_r) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for k in 0..n {
            self.tree.poses(|j| angle(&joints, k, j), &mut poses);
            for (i, p) in poses.iter().enumerate() {
                link_poses[i].push(*p);
            }
            for (c, out) in self.cylinders.iter().zip(&mut cyl) {
                let base = poses[c.pins[0]].translation.vector;
                let rod = poses[c.pins[1]].translation.vector;
                let axis = rod - base;
                let len = axis.norm().max(1e-6);
                let dir = axis / len;
                let rot = z_to(&dir);
                let barrel_len = (c.mount.closed_length - 0.05).max(0.05);
                let rod_len = c.mount.stroke + 0.05;
                out[0].push((Point3::from(base + dir * (barrel_len / 2.0)), rot));
                out[1].push((Point3::from(rod - dir * (rod_len / 2.0)), rot));
            }
            if let Some(tip) = self.tip {
                let a = poses[tip].translation.vector;
                tip_a.push(f32x3(&a));
                self.tree.poses(
                    |j| angle(&reference, k, j).or_else(|| angle(&joints, k, j)),
                    &mut ref_poses,
                );
                tip_r.push(f32x3(&ref_poses[tip].translation.vector));
            }
        }
        // Links that no recorded joint moves keep the pose of the first tick: logged once.
        let moving = self
            .tree
            .moving(|j| joints.iter().any(|(name, _)| name == j));
        for ((link, poses), moving) in self.tree.links.iter().zip(&link_poses).zip(moving) {
            let path = format!("{}/links/{}", self.root, link.name);
            if !moving {
                if !self.static_done {
                    let p = &poses[0];
                    rec.log_static(
                        path,
                        &rerun::Transform3D::from_translation_rotation(
                            f32x3(&p.translation.vector),
                            quat(&p.rotation),
                        ),
                    )?;
                }
                continue;
            }
            rec.send_columns(
                path,
                time.clone(),
                rerun::Transform3D::update_fields()
                    .with_many_translation(poses.iter().map(|p| f32x3(&p.translation.vector)))
                    .with_many_quaternion(poses.iter().map(|p| quat(&p.rotation)))
                    .columns_of_unit_batches()?,
            )?;
        }
        self.static_done = true;
        for (c, [barrel, rod]) in self.cylinders.iter().zip(&cyl) {
            let name = &c.mount.name;
            let p_cap = (cols.column)(&format!("{name}_p_cap_pa")).unwrap_or_else(|| vec![0.0; n]);
            let full = self.full_scale;
            rec.send_columns(
                format!("{}/cylinders/{name}/barrel", self.root),
                time.clone(),
                rerun::Cylinders3D::update_fields()
                    .with_centers(barrel.iter().map(|(p, _)| f32x3(&p.coords)))
                    .with_quaternions(barrel.iter().map(|(_, q)| quat(q)))
                    .with_colors(p_cap.iter().map(|&p| pressure_color(p, full)))
                    .columns_of_unit_batches()?,
            )?;
            rec.send_columns(
                format!("{}/cylinders/{name}/rod", self.root),
                time.clone(),
                rerun::Cylinders3D::update_fields()
                    .with_centers(rod.iter().map(|(p, _)| f32x3(&p.coords)))
                    .with_quaternions(rod.iter().map(|(_, q)| quat(q)))
                    .columns_of_unit_batches()?,
            )?;
        }
        if self.tip.is_some() {
            for (leaf, points) in [("actual", &tip_a), ("reference", &tip_r)] {
                rec.send_columns(
                    format!("{}/tip/{leaf}", self.root),
                    time.clone(),
                    rerun::Points3D::update_fields()
                        .with_positions(points.iter().copied())
                        .columns_of_unit_batches()?,
                )?;
            }
            // The soil force on the edge (world frame), 1 m per 10 kN.
            let force: Vec<Option<Vec<f64>>> = ["soil.force_x", "soil.force_y", "soil.force_z"]
                .iter()
                .map(|c| (cols.column)(c))
                .collect();
            if let [Some(fx), Some(fy), Some(fz)] = force.as_slice() {
                let scale = 1e-4;
                rec.send_columns(
                    format!("{}/soil_force", self.root),
                    time.clone(),
                    rerun::Arrows3D::update_fields()
                        .with_vectors((0..n).map(|k| {
                            [
                                (fx[k] * scale) as f32,
                                (fy[k] * scale) as f32,
                                (fz[k] * scale) as f32,
                            ]
                        }))
                        .with_origins(tip_a.iter().copied())
                        .columns_of_unit_batches()?,
                )?;
            }
            self.tip_actual.extend(tip_a);
            self.tip_reference.extend(tip_r);
        }
        Ok(())
    }
}

fn log_rig_static(rec: &RecordingStream, rig: &BenchRig) -> Result<(), Error> {
    let root = paths::BENCH_RIG;
    let (stroke, end_cap) = (rig.stroke as f32, 0.04_f32);
    let barrel_len = stroke + 2.0 * end_cap;
    let rod_len = stroke + 0.15;
    rec.log_static(
        format!("{root}/base"),
        &rerun::Boxes3D::from_centers_and_half_sizes([[0.0, 0.0, -0.02]], [[0.25, 0.25, 0.02]])
            .with_colors([rerun::Color::from_rgb(90, 90, 90)])
            .with_fill_mode(rerun::FillMode::Solid),
    )?;
    rec.log_static(
        format!("{root}/barrel"),
        &rerun::Cylinders3D::from_lengths_and_radii(
            [barrel_len],
            [rig.piston_diameter as f32 / 2.0 + 0.01],
        )
        .with_centers([[0.0, 0.0, barrel_len / 2.0]])
        .with_fill_mode(rerun::FillMode::Solid),
    )?;
    // Rod, piston and load move together: the rod entity's transform is the rod position.
    rec.log_static(
        format!("{root}/rod/shaft"),
        &rerun::Cylinders3D::from_lengths_and_radii([rod_len], [rig.rod_diameter as f32 / 2.0])
            .with_centers([[0.0, 0.0, end_cap + rod_len / 2.0]])
            .with_colors([rerun::Color::from_rgb(200, 200, 210)])
            .with_fill_mode(rerun::FillMode::Solid),
    )?;
    rec.log_static(
        format!("{root}/rod/piston"),
        &rerun::Cylinders3D::from_lengths_and_radii([0.02_f32], [rig.piston_diameter as f32 / 2.0])
            .with_centers([[0.0, 0.0, end_cap]])
            .with_colors([rerun::Color::from_rgb(120, 120, 130)])
            .with_fill_mode(rerun::FillMode::Solid),
    )?;
    rec.log_static(
        format!("{root}/rod/load"),
        &rerun::Boxes3D::from_centers_and_half_sizes(
            [[0.0, 0.0, end_cap + rod_len + 0.06]],
            [[0.12, 0.12, 0.06]],
        )
        .with_colors([rerun::Color::from_rgb(230, 160, 30)])
        .with_fill_mode(rerun::FillMode::Solid),
    )?;
    Ok(())
}

fn log_rig(rec: &RecordingStream, rig: &BenchRig, cols: &SceneColumns<'_>) -> Result<(), Error> {
    // The bench has one cylinder: the run's first.
    let Some(name) = cols.first_cylinder else {
        return Ok(());
    };
    let (Some(x), Some(p_cap)) = (
        (cols.column)(&format!("{name}_pos_m")),
        (cols.column)(&format!("{name}_p_cap_pa")),
    ) else {
        return Ok(());
    };
    let time = [sim_time(cols.t_s)];
    rec.send_columns(
        format!("{}/rod", paths::BENCH_RIG),
        time.clone(),
        rerun::Transform3D::update_fields()
            .with_many_translation(x.iter().map(|&x| [0.0, 0.0, x as f32]))
            .columns_of_unit_batches()?,
    )?;
    rec.send_columns(
        format!("{}/barrel", paths::BENCH_RIG),
        time,
        rerun::Cylinders3D::update_fields()
            .with_colors(
                p_cap
                    .iter()
                    .map(|&p| pressure_color(p, rig.pressure_full_scale_pa)),
            )
            .columns_of_unit_batches()?,
    )?;
    Ok(())
}
