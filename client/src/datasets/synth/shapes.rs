//! Analytic obstacle primitives and their ray intersections.
//!
//! Rays are `origin + t * dir` with `dir` not normalised (the renderer scales it so that `t`
//! is the depth along the optical axis); every test here works for any `dir`.

use super::geometry::Vec3;

/// One analytic solid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Shape {
    /// A ball.
    Sphere {
        /// Centre.
        centre: Vec3,
        /// Radius, m.
        radius: f64,
    },
    /// An ellipsoid with semi-axes `radii`, turned by `yaw` radians about the vertical.
    Ellipsoid {
        /// Centre.
        centre: Vec3,
        /// Semi-axes along its own x, y, z.
        radii: Vec3,
        /// Rotation about the world z axis.
        yaw: f64,
    },
    /// A capped cylinder.
    Cylinder {
        /// Centre of the axis segment.
        centre: Vec3,
        /// Unit axis.
        axis: Vec3,
        /// Radius, m.
        radius: f64,
        /// Half the length along the axis, m.
        half_length: f64,
    },
}

/// Where a ray meets a shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ShapeHit {
    /// Ray parameter of the hit.
    pub(crate) t: f64,
    /// Outward unit normal.
    pub(crate) normal: Vec3,
}

/// Smallest root of `a t^2 + b t + c` above `t_min`, if below `t_max`.
fn nearest_root(a: f64, b: f64, c: f64, t_min: f64, t_max: f64) -> Option<f64> {
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 || a <= 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let t0 = (-b - s) / (2.0 * a);
    let t1 = (-b + s) / (2.0 * a);
    [t0, t1].into_iter().find(|&t| t > t_min && t < t_max)
}

fn rotate_z(v: Vec3, angle: f64) -> Vec3 {
    let (s, c) = angle.sin_cos();
    Vec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

impl Shape {
    /// A sphere that contains the shape: centre and radius.
    pub(crate) fn bound(&self) -> (Vec3, f64) {
        match *self {
            Shape::Sphere { centre, radius } => (centre, radius),
            Shape::Ellipsoid { centre, radii, .. } => (centre, radii.x.max(radii.y).max(radii.z)),
            Shape::Cylinder {
                centre,
                radius,
                half_length,
                ..
            } => (centre, (radius * radius + half_length * half_length).sqrt()),
        }
    }

    /// The first hit with `t_min < t < t_max`.
    pub(crate) fn intersect(&self, o: Vec3, d: Vec3, t_min: f64, t_max: f64) -> Option<ShapeHit> {
        match *self {
            Shape::Sphere { centre, radius } => {
                let oc = o - centre;
                let t = nearest_root(
                    d.dot(d),
                    2.0 * oc.dot(d),
                    oc.dot(oc) - radius * radius,
                    t_min,
                    t_max,
                )?;
                Some(ShapeHit {
                    t,
                    normal: (o + d * t - centre) * (1.0 / radius),
                })
            }
            Shape::Ellipsoid { centre, radii, yaw } => {
                let inv = Vec3::new(1.0 / radii.x, 1.0 / radii.y, 1.0 / radii.z);
                let lo = rotate_z(o - centre, -yaw).scale(inv);
                let ld = rotate_z(d, -yaw).scale(inv);
                let t = nearest_root(ld.dot(ld), 2.0 * lo.dot(ld), lo.dot(lo) - 1.0, t_min, t_max)?;
                let unit_point = lo + ld * t;
                let normal = rotate_z(unit_point.scale(inv), yaw).normalized();
                Some(ShapeHit { t, normal })
            }
            Shape::Cylinder {
                centre,
                axis,
                radius,
                half_length,
            } => {
                let oc = o - centre;
                let (oa, da) = (oc.dot(axis), d.dot(axis));
                let oc_p = oc - axis * oa;
                let d_p = d - axis * da;
                let mut best: Option<ShapeHit> = None;
                let disc_a = d_p.dot(d_p);
                if disc_a > 0.0 {
                    let (a, b, c) = (
                        disc_a,
                        2.0 * oc_p.dot(d_p),
                        oc_p.dot(oc_p) - radius * radius,
                    );
                    let disc = b * b - 4.0 * a * c;
                    if disc >= 0.0 {
                        let s = disc.sqrt();
                        for t in [(-b - s) / (2.0 * a), (-b + s) / (2.0 * a)] {
                            if t > t_min && t < t_max && (oa + t * da).abs() <= half_length {
                                let radial = oc_p + d_p * t;
                                best = Some(ShapeHit {
                                    t,
                                    normal: radial * (1.0 / radius),
                                });
                                break;
                            }
                        }
                    }
                }
                if da != 0.0 {
                    for side in [-1.0, 1.0] {
                        let t = (side * half_length - oa) / da;
                        let limit = best.map_or(t_max, |h| h.t);
                        if t > t_min && t < limit {
                            let radial = oc_p + d_p * t;
                            if radial.dot(radial) <= radius * radius {
                                best = Some(ShapeHit {
                                    t,
                                    normal: axis * side,
                                });
                            }
                        }
                    }
                }
                best
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_are_hit_where_expected() {
        let o = Vec3::new(0.0, 0.0, 0.0);
        let d = Vec3::new(2.0, 0.0, 0.0);
        let sphere = Shape::Sphere {
            centre: Vec3::new(10.0, 0.0, 0.0),
            radius: 1.0,
        };
        let hit = sphere.intersect(o, d, 0.0, f64::INFINITY).unwrap();
        assert!((hit.t - 4.5).abs() < 1e-12 && (hit.normal.x + 1.0).abs() < 1e-12);

        let ellipsoid = Shape::Ellipsoid {
            centre: Vec3::new(10.0, 0.0, 0.0),
            radii: Vec3::new(0.5, 3.0, 1.0),
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let hit = ellipsoid.intersect(o, d, 0.0, f64::INFINITY).unwrap();
        assert!((hit.t - 3.5).abs() < 1e-9, "{}", hit.t);

        let bale = Shape::Cylinder {
            centre: Vec3::new(10.0, 0.0, 0.0),
            axis: Vec3::new(0.0, 1.0, 0.0),
            radius: 0.7,
            half_length: 0.6,
        };
        let hit = bale.intersect(o, d, 0.0, f64::INFINITY).unwrap();
        assert!((hit.t - 4.65).abs() < 1e-9);
        let end_on = bale.intersect(
            Vec3::new(10.0, -5.0, 0.1),
            Vec3::new(0.0, 1.0, 0.0),
            0.0,
            99.0,
        );
        let end_on = end_on.unwrap();
        assert!((end_on.t - 4.4).abs() < 1e-9 && (end_on.normal.y + 1.0).abs() < 1e-12);
        assert!(
            bale.intersect(o, Vec3::new(0.0, 0.0, 1.0), 0.0, 99.0)
                .is_none()
        );
    }
}
