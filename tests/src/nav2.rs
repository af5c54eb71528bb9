//! A port of the parts of Nav2's `nav2_costmap_2d` (Jazzy) that decide what farsight's
//! topics become in a costmap, to check farsight's outputs and the shipped
//! `docs/ros2/nav2_params.yaml` against them without ROS:
//!
//! - `ObservationBuffer::bufferCloud`: a source's points kept only with
//!   `min_obstacle_height <= z <= max_obstacle_height` in the costmap's global frame;
//! - `ObstacleLayer::updateBounds` (marking): a point above the layer's
//!   `max_obstacle_height`, or at a squared 3-D distance from the sensor origin at or past
//!   `obstacle_max_range^2` or below `obstacle_min_range^2`, is skipped, the others make
//!   their cell `LETHAL_OBSTACLE` (254); `raytraceFreespace` (clearing): every cell on
//!   the line from the origin's cell towards a point, between `raytrace_min_range` and
//!   `raytrace_max_range` (in cells), becomes `FREE_SPACE` (0), clearing before marking;
//! - `StaticLayer::interpretValue`: an `OccupancyGrid` value (read as an unsigned char,
//!   `-1` is 255) is `NO_INFORMATION` (255) when `track_unknown_space` and it is the
//!   unknown value, else `FREE_SPACE` for the unknown value; `LETHAL_OBSTACLE` at or
//!   above `lethal_cost_threshold`; `FREE_SPACE` below it with `trinary_costmap`; else
//!   `value / lethal_cost_threshold * 254`.

use serde_yaml::Value;

/// `nav2_costmap_2d::LETHAL_OBSTACLE`.
pub const LETHAL_OBSTACLE: u8 = 254;
/// `nav2_costmap_2d::NO_INFORMATION`.
pub const NO_INFORMATION: u8 = 255;
/// `nav2_costmap_2d::FREE_SPACE`.
pub const FREE_SPACE: u8 = 0;

/// One observation source of an obstacle layer, with Nav2's defaults for keys not given.
#[derive(Debug, Clone, PartialEq)]
pub struct Source {
    /// `topic`.
    pub topic: String,
    /// `marking`.
    pub marking: bool,
    /// `clearing`.
    pub clearing: bool,
    /// `min_obstacle_height` (default 0).
    pub min_obstacle_height: f64,
    /// `max_obstacle_height` (default 0).
    pub max_obstacle_height: f64,
    /// `obstacle_max_range` (default 2.5).
    pub obstacle_max_range: f64,
    /// `obstacle_min_range` (default 0).
    pub obstacle_min_range: f64,
    /// `raytrace_max_range` (default 3).
    pub raytrace_max_range: f64,
    /// `raytrace_min_range` (default 0).
    pub raytrace_min_range: f64,
}

/// The costmap-wide and layer settings that matter here.
#[derive(Debug, Clone, PartialEq)]
pub struct Costmap {
    /// `lethal_cost_threshold` (default 100).
    pub lethal_cost_threshold: u8,
    /// `trinary_costmap` (default true).
    pub trinary_costmap: bool,
    /// `track_unknown_space` (default false).
    pub track_unknown_space: bool,
    /// The obstacle layer's `max_obstacle_height` (default 2).
    pub layer_max_obstacle_height: f64,
    /// Its sources, by name.
    pub sources: Vec<(String, Source)>,
}

fn f64_or(map: &Value, key: &str, default: f64) -> f64 {
    map.get(key).and_then(Value::as_f64).unwrap_or(default)
}

fn bool_or(map: &Value, key: &str, default: bool) -> bool {
    map.get(key).and_then(Value::as_bool).unwrap_or(default)
}

impl Costmap {
    /// The settings of costmap `costmap` (e.g. `local_costmap`) in a Nav2 params YAML,
    /// its obstacle layer the plugin `nav2_costmap_2d::ObstacleLayer`.
    pub fn from_yaml(yaml: &str, costmap: &str) -> Self {
        let root: Value = serde_yaml::from_str(yaml).expect("the params file is YAML");
        let params = &root[costmap][costmap]["ros__parameters"];
        let plugins = params["plugins"].as_sequence().expect("plugins");
        let layer = plugins
            .iter()
            .filter_map(Value::as_str)
            .map(|name| &params[name])
            .find(|layer| layer["plugin"].as_str() == Some("nav2_costmap_2d::ObstacleLayer"))
            .expect("an obstacle layer");
        let names = layer["observation_sources"]
            .as_str()
            .expect("observation_sources");
        let sources = names
            .split_whitespace()
            .map(|name| {
                let s = &layer[name];
                let source = Source {
                    topic: s["topic"].as_str().unwrap_or_default().to_owned(),
                    marking: bool_or(s, "marking", true),
                    clearing: bool_or(s, "clearing", false),
                    min_obstacle_height: f64_or(s, "min_obstacle_height", 0.0),
                    max_obstacle_height: f64_or(s, "max_obstacle_height", 0.0),
                    obstacle_max_range: f64_or(s, "obstacle_max_range", 2.5),
                    obstacle_min_range: f64_or(s, "obstacle_min_range", 0.0),
                    raytrace_max_range: f64_or(s, "raytrace_max_range", 3.0),
                    raytrace_min_range: f64_or(s, "raytrace_min_range", 0.0),
                };
                (name.to_owned(), source)
            })
            .collect();
        Costmap {
            lethal_cost_threshold: params["lethal_cost_threshold"].as_u64().unwrap_or(100) as u8,
            trinary_costmap: bool_or(params, "trinary_costmap", true),
            track_unknown_space: bool_or(params, "track_unknown_space", false),
            layer_max_obstacle_height: f64_or(layer, "max_obstacle_height", 2.0),
            sources,
        }
    }

    /// The source reading `topic`.
    pub fn source(&self, topic: &str) -> &Source {
        &self
            .sources
            .iter()
            .find(|(_, s)| s.topic == topic)
            .unwrap_or_else(|| panic!("no source reads {topic}"))
            .1
    }

    /// `StaticLayer::interpretValue` of a grid value.
    pub fn interpret(&self, value: i8) -> u8 {
        let value = value as u8;
        let unknown = 255u8;
        if value == unknown {
            return if self.track_unknown_space {
                NO_INFORMATION
            } else {
                FREE_SPACE
            };
        }
        if value >= self.lethal_cost_threshold {
            LETHAL_OBSTACLE
        } else if self.trinary_costmap {
            FREE_SPACE
        } else {
            (f64::from(value) / f64::from(self.lethal_cost_threshold) * f64::from(LETHAL_OBSTACLE))
                as u8
        }
    }
}

/// A square-celled grid in the global frame (`cols x rows` cells of `resolution`, cell
/// (0, 0)'s outer corner at `origin`), every cell starting `NO_INFORMATION`.
#[derive(Debug, Clone)]
pub struct Layer {
    /// Cell side, metres.
    pub resolution: f64,
    /// Cells along x.
    pub cols: usize,
    /// Cells along y.
    pub rows: usize,
    /// The outer corner of cell (0, 0).
    pub origin: [f64; 2],
    /// `rows * cols` costs, row-major.
    pub cells: Vec<u8>,
}

impl Layer {
    /// An all-unknown layer.
    pub fn new(resolution: f64, cols: usize, rows: usize, origin: [f64; 2]) -> Self {
        Layer {
            resolution,
            cols,
            rows,
            origin,
            cells: vec![NO_INFORMATION; cols * rows],
        }
    }

    /// `worldToMap`: the cell of `(x, y)`, if on the layer.
    pub fn cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let col = ((x - self.origin[0]) / self.resolution).floor();
        let row = ((y - self.origin[1]) / self.resolution).floor();
        ((0.0..self.cols as f64).contains(&col) && (0.0..self.rows as f64).contains(&row))
            .then_some((col as usize, row as usize))
    }

    /// The cost of the cell of `(x, y)`.
    pub fn at(&self, x: f64, y: f64) -> Option<u8> {
        self.cell(x, y).map(|(c, r)| self.cells[r * self.cols + c])
    }

    /// Clears along the line from the sensor `origin` to each point of a clearing
    /// source, then marks each point of a marking source (global-frame `[x, y, z]`),
    /// as `ObstacleLayer::updateBounds` does.
    pub fn update(
        &mut self,
        costmap: &Costmap,
        origin: [f64; 3],
        observations: &[(&Source, &[[f64; 3]])],
    ) {
        let kept = |source: &Source, p: &[f64; 3]| {
            (source.min_obstacle_height..=source.max_obstacle_height).contains(&p[2])
        };
        for (source, points) in observations.iter().filter(|(s, _)| s.clearing) {
            for p in points.iter().filter(|p| kept(source, p)) {
                self.raytrace(origin, *p, source);
            }
        }
        for (source, points) in observations.iter().filter(|(s, _)| s.marking) {
            for p in points.iter().filter(|p| kept(source, p)) {
                if p[2] > costmap.layer_max_obstacle_height {
                    continue;
                }
                let sq = (0..3).map(|k| (p[k] - origin[k]).powi(2)).sum::<f64>();
                if sq >= source.obstacle_max_range.powi(2) || sq < source.obstacle_min_range.powi(2)
                {
                    continue;
                }
                if let Some((c, r)) = self.cell(p[0], p[1]) {
                    self.cells[r * self.cols + c] = LETHAL_OBSTACLE;
                }
            }
        }
    }

    /// Frees the cells from `origin`'s towards `p`'s, within the source's raytrace
    /// ranges (in cells, as `raytraceLine` counts them), the end point's cell included.
    fn raytrace(&mut self, origin: [f64; 3], p: [f64; 3], source: &Source) {
        let to_cells = |x: f64, y: f64| {
            [
                (x - self.origin[0]) / self.resolution,
                (y - self.origin[1]) / self.resolution,
            ]
        };
        let (a, b) = (to_cells(origin[0], origin[1]), to_cells(p[0], p[1]));
        let length = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let (max, min) = (
            source.raytrace_max_range / self.resolution,
            source.raytrace_min_range / self.resolution,
        );
        let end = length.min(max);
        let steps = (end * 4.0).ceil() as usize;
        for i in 0..=steps {
            let t = if steps == 0 {
                0.0
            } else {
                end * i as f64 / steps as f64
            };
            if t < min {
                continue;
            }
            let f = if length > 0.0 { t / length } else { 0.0 };
            let (x, y) = (a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f);
            let (col, row) = (x.floor(), y.floor());
            if (0.0..self.cols as f64).contains(&col) && (0.0..self.rows as f64).contains(&row) {
                self.cells[row as usize * self.cols + col as usize] = FREE_SPACE;
            }
        }
    }
}
