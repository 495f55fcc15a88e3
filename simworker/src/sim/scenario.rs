//! The scenario model: what a GPUDrive JSON file or the procedural generator
//! describes, plus the per-scenario attributes the heuristic curricula rank by.
//!
//! Raw data is kept as loaded (f32, like GPUDrive's `float` fields) so that an
//! export writes back exactly what was read. Everything the simulator derives
//! from it (road segments, spatial grids, the world's object list, controlled
//! agents) lives in [`ScenarioIndex`], built once per scenario on first use and
//! shared by every world that plays it.

use std::sync::{Arc, OnceLock};

use super::index::ScenarioIndex;
use super::{LOG_LEN, MAX_AGENTS, MAX_OBJECTS};

/// Road element type, exactly the `type` strings of GPUDrive's processed WOMD files.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RoadType {
    Lane,
    RoadLine,
    RoadEdge,
    StopSign,
    Crosswalk,
    SpeedBump,
    Driveway,
}

impl RoadType {
    pub const ALL: [RoadType; 7] = [
        RoadType::Lane,
        RoadType::RoadLine,
        RoadType::RoadEdge,
        RoadType::StopSign,
        RoadType::Crosswalk,
        RoadType::SpeedBump,
        RoadType::Driveway,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            RoadType::Lane => "lane",
            RoadType::RoadLine => "road_line",
            RoadType::RoadEdge => "road_edge",
            RoadType::StopSign => "stop_sign",
            RoadType::Crosswalk => "crosswalk",
            RoadType::SpeedBump => "speed_bump",
            RoadType::Driveway => "driveway",
        }
    }

    pub fn parse(s: &str) -> Option<RoadType> {
        RoadType::ALL.into_iter().find(|t| t.as_str() == s)
    }

    /// Position in the 7-way one-hot of the road observation. The order is
    /// GPUDrive's `EntityType` order (None, RoadEdge, RoadLine, RoadLane,
    /// CrossWalk, SpeedBump, StopSign); `driveway` maps to GPUDrive's `None`
    /// (index 0), which is how GPUDrive's loader classifies it.
    pub fn one_hot_index(self) -> usize {
        match self {
            RoadType::Driveway => 0,
            RoadType::RoadEdge => 1,
            RoadType::RoadLine => 2,
            RoadType::Lane => 3,
            RoadType::Crosswalk => 4,
            RoadType::SpeedBump => 5,
            RoadType::StopSign => 6,
        }
    }

    /// Polyline types: simplified on load and split into one segment per pair of points.
    pub fn is_polyline(self) -> bool {
        matches!(
            self,
            RoadType::Lane | RoadType::RoadLine | RoadType::RoadEdge
        )
    }
}

/// Object type, as in the `type` field of an object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ObjectType {
    Vehicle,
    Pedestrian,
    Cyclist,
}

impl ObjectType {
    pub fn as_str(self) -> &'static str {
        match self {
            ObjectType::Vehicle => "vehicle",
            ObjectType::Pedestrian => "pedestrian",
            ObjectType::Cyclist => "cyclist",
        }
    }
    pub fn parse(s: &str) -> Option<ObjectType> {
        [
            ObjectType::Vehicle,
            ObjectType::Pedestrian,
            ObjectType::Cyclist,
        ]
        .into_iter()
        .find(|t| t.as_str() == s)
    }
}

/// One road element: a polyline (lane, road line, road edge, driveway) or a
/// polygon/point (crosswalk, speed bump, stop sign).
#[derive(Clone, Debug, PartialEq)]
pub struct Road {
    pub kind: RoadType,
    /// x, y in metres (after the optional polyline simplification).
    pub geometry: Vec<[f32; 2]>,
    /// z per geometry point (0 where the file has none); kept only for export.
    pub z: Vec<f32>,
    pub map_element_id: Option<i64>,
    pub id: Option<i64>,
}

/// A logged trajectory. All vectors have the same length (≤ [`LOG_LEN`]);
/// a step `t` beyond the end counts as invalid. Invalid steps keep the file's
/// values (GPUDrive writes -10000) so that export is lossless; nothing reads
/// them.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Trajectory {
    pub position: Vec<[f32; 2]>,
    pub z: Vec<f32>,
    pub velocity: Vec<[f32; 2]>,
    /// Radians.
    pub heading: Vec<f32>,
    pub valid: Vec<bool>,
}

impl Trajectory {
    pub fn len(&self) -> usize {
        self.valid.len()
    }
    pub fn is_empty(&self) -> bool {
        self.valid.is_empty()
    }
    #[inline]
    pub fn valid_at(&self, t: usize) -> bool {
        t < self.valid.len() && self.valid[t]
    }
    /// Speed along the heading: |v| signed by the projection on the heading, so
    /// a logged reversing car keeps a negative speed (GPUDrive uses |v|; the sign
    /// only matters for the rare reversing logs).
    #[inline]
    pub fn signed_speed(&self, t: usize) -> f32 {
        let [vx, vy] = self.velocity[t];
        let s = (vx * vx + vy * vy).sqrt();
        let (sin, cos) = self.heading[t].sin_cos();
        if vx * cos + vy * sin < 0.0 { -s } else { s }
    }
}

/// One object of a scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Object {
    pub id: Option<i64>,
    pub kind: ObjectType,
    /// Metres (full size, not the 0.7 collision scale).
    pub length: f32,
    pub width: f32,
    pub height: f32,
    pub goal: [f32; 2],
    pub goal_z: f32,
    /// GPUDrive's `mark_as_expert`: such objects always replay their logs.
    pub mark_as_expert: bool,
    pub log: Trajectory,
}

/// Per-scenario attributes used by the heuristic curricula (`dense`, `fast`,
/// `far`) and by plots. Computed from the scenario by [`Scenario::new`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScenarioAttributes {
    /// Number of controlled agents (SPEC §4 rule, ≤ [`MAX_AGENTS`]).
    pub controlled_agents: u32,
    /// Mean logged speed (m/s) of the controlled agents over their valid steps
    /// (of all world objects when no agent is controlled).
    pub mean_speed: f64,
    /// Mean distance (m) over pairs of controlled agents at t = 0; 0 with fewer than two.
    pub mean_pairwise_distance: f64,
    /// `womd` for JSON files, the generator family for procedural scenarios.
    pub family: String,
}

/// A driving scenario. Construct with [`Scenario::new`] (or the loaders); the
/// raw fields are public for inspection and export, and must not be changed
/// after the scenario was first simulated (the derived [`ScenarioIndex`] is
/// cached).
#[derive(Debug)]
pub struct Scenario {
    pub name: String,
    pub scenario_id: String,
    pub roads: Vec<Road>,
    pub objects: Vec<Object>,
    pub attributes: ScenarioAttributes,
    /// The file's `tl_states` and `metadata`, kept verbatim for export.
    pub tl_states: serde_json::Value,
    pub metadata: serde_json::Value,
    index: OnceLock<Arc<ScenarioIndex>>,
}

impl Clone for Scenario {
    fn clone(&self) -> Self {
        Scenario {
            name: self.name.clone(),
            scenario_id: self.scenario_id.clone(),
            roads: self.roads.clone(),
            objects: self.objects.clone(),
            attributes: self.attributes.clone(),
            tl_states: self.tl_states.clone(),
            metadata: self.metadata.clone(),
            index: OnceLock::new(),
        }
    }
}

impl PartialEq for Scenario {
    fn eq(&self, o: &Self) -> bool {
        self.name == o.name
            && self.scenario_id == o.scenario_id
            && self.roads == o.roads
            && self.objects == o.objects
            && self.attributes == o.attributes
            && self.tl_states == o.tl_states
            && self.metadata == o.metadata
    }
}

impl Scenario {
    /// Builds a scenario and computes its attributes. `family` is stored in the
    /// attributes.
    pub fn new(
        name: String,
        scenario_id: String,
        roads: Vec<Road>,
        objects: Vec<Object>,
        family: &str,
    ) -> Scenario {
        let mut s = Scenario {
            name,
            scenario_id,
            roads,
            objects,
            attributes: ScenarioAttributes {
                controlled_agents: 0,
                mean_speed: 0.0,
                mean_pairwise_distance: 0.0,
                family: family.to_string(),
            },
            tl_states: serde_json::Value::Object(Default::default()),
            metadata: serde_json::Value::Object(Default::default()),
            index: OnceLock::new(),
        };
        s.attributes = s.compute_attributes(family);
        s
    }

    /// Objects that exist in a world: the first [`MAX_OBJECTS`] valid at t = 0,
    /// in object order (GPUDrive's rule). Returns indices into `objects`.
    pub fn world_objects(&self) -> Vec<usize> {
        self.objects
            .iter()
            .enumerate()
            .filter(|(_, o)| o.log.valid_at(0))
            .map(|(i, _)| i)
            .take(MAX_OBJECTS)
            .collect()
    }

    /// Whether object `i` is a controlled agent (SPEC §4): a vehicle valid at
    /// t = 0, not `mark_as_expert`, whose goal is at least 0.2 m from its start.
    /// (The world additionally caps agents at [`MAX_AGENTS`].)
    pub fn is_controllable(&self, i: usize) -> bool {
        let o = &self.objects[i];
        if o.kind != ObjectType::Vehicle || o.mark_as_expert || !o.log.valid_at(0) {
            return false;
        }
        let [x, y] = o.log.position[0];
        let (dx, dy) = (o.goal[0] - x, o.goal[1] - y);
        (dx * dx + dy * dy).sqrt() >= 0.2
    }

    /// Controlled agents in controlled-agent order (object order), as object indices.
    pub fn controlled_agents(&self) -> Vec<usize> {
        self.world_objects()
            .into_iter()
            .filter(|&i| self.is_controllable(i))
            .take(MAX_AGENTS)
            .collect()
    }

    /// The derived simulation data, built on first use.
    pub fn index(&self) -> &Arc<ScenarioIndex> {
        self.index
            .get_or_init(|| Arc::new(ScenarioIndex::build(self)))
    }

    fn compute_attributes(&self, family: &str) -> ScenarioAttributes {
        let agents = self.controlled_agents();
        let speed_set: Vec<usize> = if agents.is_empty() {
            self.world_objects()
        } else {
            agents.clone()
        };
        let (mut sum, mut n) = (0.0f64, 0usize);
        for &i in &speed_set {
            let log = &self.objects[i].log;
            for t in 0..log.len().min(LOG_LEN) {
                if log.valid[t] {
                    let [vx, vy] = log.velocity[t];
                    sum += ((vx * vx + vy * vy) as f64).sqrt();
                    n += 1;
                }
            }
        }
        let (mut dsum, mut dn) = (0.0f64, 0usize);
        for (a, &i) in agents.iter().enumerate() {
            for &j in &agents[a + 1..] {
                let p = self.objects[i].log.position[0];
                let q = self.objects[j].log.position[0];
                dsum += (((p[0] - q[0]) as f64).powi(2) + ((p[1] - q[1]) as f64).powi(2)).sqrt();
                dn += 1;
            }
        }
        ScenarioAttributes {
            controlled_agents: agents.len() as u32,
            mean_speed: if n > 0 { sum / n as f64 } else { 0.0 },
            mean_pairwise_distance: if dn > 0 { dsum / dn as f64 } else { 0.0 },
            family: family.to_string(),
        }
    }
}
