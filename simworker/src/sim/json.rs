//! GPUDrive processed-WOMD JSON: loading (exactly the format of the files in
//! `data/gpudrive-examples/`), GPUDrive's road-polyline simplification, export,
//! and [`load_scenarios`], which resolves a scenario source string.
//!
//! The file is parsed into a `serde_json::Value` first and then walked by hand:
//! that costs a few milliseconds per megabyte but lets every error name the
//! JSON path (`objects[3].position[17].x`) and say what was expected.

use std::path::{Path, PathBuf};

use serde_json::{Map, Value, json};

use super::scenario::{Object, ObjectType, Road, RoadType, Scenario, Trajectory};
use super::{LOG_LEN, procedural};

/// Errors of the scenario loaders. Each says what was wrong and where.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not valid JSON: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{file}: field `{field}`: expected {expected}, found {found}")]
    Field {
        file: String,
        field: String,
        expected: String,
        found: String,
    },
    #[error("{file}: object {object}: {message}")]
    Object {
        file: String,
        object: usize,
        message: String,
    },
    #[error(
        "scenario source `{source_str}`: {message} (expected `procedural:N`, `procedural:N:seed=S`, a .json file or a directory of them)"
    )]
    Source { source_str: String, message: String },
}

/// Options of the JSON loader.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LoadOptions {
    /// GPUDrive's polyline reduction: for lane / road-line / road-edge polylines
    /// of ≥ 10 segments, drop middle points whose triangle with their kept
    /// neighbours has an area below this (m²). 0 disables it. GPUDrive's default 0.1.
    pub polyline_reduction_threshold: f32,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            polyline_reduction_threshold: 0.1,
        }
    }
}

/// Loads scenarios from a source string with default [`LoadOptions`]:
/// `procedural:N` (N scenarios, generator seed 0), `procedural:N:seed=S`, a path
/// to one GPUDrive `.json` file, or a directory of them (sorted by file name).
pub fn load_scenarios(source: &str) -> Result<Vec<Scenario>, ScenarioError> {
    load_scenarios_with(source, &LoadOptions::default())
}

/// [`load_scenarios`] with explicit options (they apply to JSON files only; the
/// generator's polylines are already minimal).
pub fn load_scenarios_with(
    source: &str,
    opts: &LoadOptions,
) -> Result<Vec<Scenario>, ScenarioError> {
    if let Some(rest) = source.strip_prefix("procedural:") {
        let bad = |m: &str| ScenarioError::Source {
            source_str: source.to_string(),
            message: m.to_string(),
        };
        let mut parts = rest.split(':');
        let n: usize = parts
            .next()
            .unwrap_or("")
            .parse()
            .map_err(|_| bad("N is not a non-negative integer"))?;
        let mut seed = 0u64;
        for p in parts {
            match p.strip_prefix("seed=") {
                Some(s) => {
                    seed = s
                        .parse()
                        .map_err(|_| bad("seed is not a non-negative integer"))?
                }
                None => return Err(bad(&format!("unknown option `{p}`"))),
            }
        }
        return Ok((0..n)
            .map(|i| procedural::generate(seed, i as u64))
            .collect());
    }
    let path = Path::new(source);
    let meta = std::fs::metadata(path).map_err(|e| ScenarioError::Io {
        path: path.into(),
        source: e,
    })?;
    if meta.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| ScenarioError::Io {
                path: path.into(),
                source: e,
            })?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(ScenarioError::Source {
                source_str: source.to_string(),
                message: "the directory holds no .json file".into(),
            });
        }
        files.iter().map(|f| load_json_file(f, opts)).collect()
    } else {
        Ok(vec![load_json_file(path, opts)?])
    }
}

/// Loads one GPUDrive JSON file.
pub fn load_json_file(path: &Path, opts: &LoadOptions) -> Result<Scenario, ScenarioError> {
    let text = std::fs::read(path).map_err(|e| ScenarioError::Io {
        path: path.into(),
        source: e,
    })?;
    let v: Value = serde_json::from_slice(&text).map_err(|e| ScenarioError::Json {
        path: path.into(),
        source: e,
    })?;
    scenario_from_json(&v, &path.display().to_string(), opts)
}

fn kind_of(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("boolean {b}"),
        Value::Number(n) => format!("number {n}"),
        Value::String(s) if s.len() <= 40 => format!("string {s:?}"),
        Value::String(_) => "a string".into(),
        Value::Array(a) => format!("an array of {}", a.len()),
        Value::Object(_) => "an object".into(),
    }
}

/// Walks a JSON value keeping the path for error messages.
struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn err(&self, field: &str, expected: &str, found: Option<&Value>) -> ScenarioError {
        ScenarioError::Field {
            file: self.file.to_string(),
            field: field.to_string(),
            expected: expected.to_string(),
            found: found
                .map(kind_of)
                .unwrap_or_else(|| "nothing (missing)".into()),
        }
    }
    fn obj<'v>(&self, v: &'v Value, field: &str) -> Result<&'v Map<String, Value>, ScenarioError> {
        v.as_object()
            .ok_or_else(|| self.err(field, "an object", Some(v)))
    }
    fn get<'v>(
        &self,
        m: &'v Map<String, Value>,
        key: &str,
        field: &str,
    ) -> Result<&'v Value, ScenarioError> {
        m.get(key)
            .ok_or_else(|| self.err(&format!("{field}.{key}"), "a value", None))
    }
    fn arr<'v>(
        &self,
        m: &'v Map<String, Value>,
        key: &str,
        field: &str,
    ) -> Result<&'v Vec<Value>, ScenarioError> {
        let v = self.get(m, key, field)?;
        v.as_array()
            .ok_or_else(|| self.err(&format!("{field}.{key}"), "an array", Some(v)))
    }
    fn num(&self, v: &Value, field: &str) -> Result<f32, ScenarioError> {
        v.as_f64()
            .map(|x| x as f32)
            .ok_or_else(|| self.err(field, "a number", Some(v)))
    }
    fn num_key(
        &self,
        m: &Map<String, Value>,
        key: &str,
        field: &str,
    ) -> Result<f32, ScenarioError> {
        self.num(self.get(m, key, field)?, &format!("{field}.{key}"))
    }
    fn opt_num(
        &self,
        m: &Map<String, Value>,
        key: &str,
        field: &str,
    ) -> Result<Option<f32>, ScenarioError> {
        match m.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(v) => self.num(v, &format!("{field}.{key}")).map(Some),
        }
    }
    fn opt_int(
        &self,
        m: &Map<String, Value>,
        key: &str,
        field: &str,
    ) -> Result<Option<i64>, ScenarioError> {
        match m.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(v) => v
                .as_i64()
                .map(Some)
                .ok_or_else(|| self.err(&format!("{field}.{key}"), "an integer", Some(v))),
        }
    }
    fn string<'v>(
        &self,
        m: &'v Map<String, Value>,
        key: &str,
        field: &str,
    ) -> Result<&'v str, ScenarioError> {
        let v = self.get(m, key, field)?;
        v.as_str()
            .ok_or_else(|| self.err(&format!("{field}.{key}"), "a string", Some(v)))
    }
    /// `{x, y[, z]}`.
    fn point(&self, v: &Value, field: &str) -> Result<([f32; 2], f32), ScenarioError> {
        let m = self.obj(v, field)?;
        let x = self.num_key(m, "x", field)?;
        let y = self.num_key(m, "y", field)?;
        let z = self.opt_num(m, "z", field)?.unwrap_or(0.0);
        Ok(([x, y], z))
    }
}

/// Converts a parsed GPUDrive JSON document into a [`Scenario`]. `file` names
/// the source in error messages.
pub fn scenario_from_json(
    v: &Value,
    file: &str,
    opts: &LoadOptions,
) -> Result<Scenario, ScenarioError> {
    let c = Ctx { file };
    let top = c.obj(v, "(top level)")?;
    let name = c.string(top, "name", "")?.to_string();
    let scenario_id = match top.get("scenario_id") {
        None | Some(Value::Null) => String::new(),
        Some(Value::String(s)) => s.clone(),
        Some(o) => return Err(c.err(".scenario_id", "a string", Some(o))),
    };
    let mut objects = Vec::new();
    for (i, ov) in c.arr(top, "objects", "")?.iter().enumerate() {
        objects.push(object_from_json(&c, ov, i)?);
    }
    let mut roads = Vec::new();
    for (i, rv) in c.arr(top, "roads", "")?.iter().enumerate() {
        roads.push(road_from_json(&c, rv, i, opts)?);
    }
    let family = if top
        .get("metadata")
        .and_then(|m| m.get("cl4ad_family"))
        .is_some()
    {
        top["metadata"]["cl4ad_family"]
            .as_str()
            .unwrap_or("womd")
            .to_string()
    } else {
        "womd".to_string()
    };
    let mut s = Scenario::new(name, scenario_id, roads, objects, &family);
    s.tl_states = top.get("tl_states").cloned().unwrap_or_else(|| json!({}));
    s.metadata = top.get("metadata").cloned().unwrap_or_else(|| json!({}));
    Ok(s)
}

fn object_from_json(c: &Ctx, v: &Value, i: usize) -> Result<Object, ScenarioError> {
    let f = format!("objects[{i}]");
    let m = c.obj(v, &f)?;
    let type_str = c.string(m, "type", &f)?;
    let kind = ObjectType::parse(type_str).ok_or_else(|| {
        c.err(
            &format!("{f}.type"),
            "one of \"vehicle\", \"pedestrian\", \"cyclist\"",
            m.get("type"),
        )
    })?;
    let pos = c.arr(m, "position", &f)?;
    let vel = c.arr(m, "velocity", &f)?;
    let head = c.arr(m, "heading", &f)?;
    let valid = c.arr(m, "valid", &f)?;
    let n = pos.len();
    for (key, len) in [
        ("velocity", vel.len()),
        ("heading", head.len()),
        ("valid", valid.len()),
    ] {
        if len != n {
            return Err(ScenarioError::Object {
                file: c.file.to_string(),
                object: i,
                message: format!(
                    "`position` has {n} steps but `{key}` has {len}; all four logs must have equal length"
                ),
            });
        }
    }
    // GPUDrive reads at most 91 steps (its MAX_POSITIONS) and ignores the rest.
    let n = n.min(LOG_LEN);
    let mut log = Trajectory::default();
    for t in 0..n {
        let (p, z) = c.point(&pos[t], &format!("{f}.position[{t}]"))?;
        log.position.push(p);
        log.z.push(z);
        let (vxy, _) = c.point(&vel[t], &format!("{f}.velocity[{t}]"))?;
        log.velocity.push(vxy);
        log.heading
            .push(c.num(&head[t], &format!("{f}.heading[{t}]"))?);
        log.valid.push(
            valid[t]
                .as_bool()
                .ok_or_else(|| c.err(&format!("{f}.valid[{t}]"), "a boolean", Some(&valid[t])))?,
        );
    }
    let (goal, goal_z) = c.point(c.get(m, "goalPosition", &f)?, &format!("{f}.goalPosition"))?;
    let length = c.num_key(m, "length", &f)?;
    let width = c.num_key(m, "width", &f)?;
    if !(length > 0.0 && width > 0.0) {
        return Err(ScenarioError::Object {
            file: c.file.to_string(),
            object: i,
            message: format!("size must be positive, found length {length}, width {width}"),
        });
    }
    let mark_as_expert = match m.get("mark_as_expert") {
        None | Some(Value::Null) => false,
        Some(Value::Bool(b)) => *b,
        Some(o) => return Err(c.err(&format!("{f}.mark_as_expert"), "a boolean", Some(o))),
    };
    Ok(Object {
        id: c.opt_int(m, "id", &f)?,
        kind,
        length,
        width,
        height: c.opt_num(m, "height", &f)?.unwrap_or(0.0),
        goal,
        goal_z,
        mark_as_expert,
        log,
    })
}

fn road_from_json(c: &Ctx, v: &Value, i: usize, opts: &LoadOptions) -> Result<Road, ScenarioError> {
    let f = format!("roads[{i}]");
    let m = c.obj(v, &f)?;
    let type_str = c.string(m, "type", &f)?;
    let kind = RoadType::parse(type_str).ok_or_else(|| {
        c.err(
            &format!("{f}.type"),
            "one of lane, road_line, road_edge, stop_sign, crosswalk, speed_bump, driveway",
            m.get("type"),
        )
    })?;
    let geom = c.arr(m, "geometry", &f)?;
    if geom.is_empty() {
        return Err(c.err(
            &format!("{f}.geometry"),
            "at least one point",
            m.get("geometry"),
        ));
    }
    let mut pts = Vec::with_capacity(geom.len());
    let mut zs = Vec::with_capacity(geom.len());
    for (k, p) in geom.iter().enumerate() {
        let (xy, z) = c.point(p, &format!("{f}.geometry[{k}]"))?;
        pts.push(xy);
        zs.push(z);
    }
    if kind.is_polyline() && opts.polyline_reduction_threshold > 0.0 {
        let keep = simplify_polyline(&pts, opts.polyline_reduction_threshold);
        if keep.len() != pts.len() {
            pts = keep.iter().map(|&k| pts[k]).collect();
            zs = keep.iter().map(|&k| zs[k]).collect();
        }
    }
    Ok(Road {
        kind,
        geometry: pts,
        z: zs,
        map_element_id: c.opt_int(m, "map_element_id", &f)?,
        id: c.opt_int(m, "id", &f)?,
    })
}

/// GPUDrive's polyline reduction (`json_serialization.hpp`), returning the kept
/// point indices. Only polylines of ≥ 10 segments are reduced. Passes repeat
/// until nothing changes: each pass walks the kept points and drops the middle
/// of (k, k₁, k₂) when the triangle area ½|…| is under `threshold`, then
/// continues from k₂; endpoints are always kept.
pub fn simplify_polyline(pts: &[[f32; 2]], threshold: f32) -> Vec<usize> {
    let n = pts.len();
    if n < 11 {
        return (0..n).collect();
    }
    let mut skip = vec![false; n];
    let mut changed = true;
    while changed {
        changed = false;
        let mut k = 0usize;
        while k + 1 < n {
            let mut k1 = k + 1;
            while k1 < n - 1 && skip[k1] {
                k1 += 1;
            }
            if k1 >= n - 1 {
                break;
            }
            let mut k2 = k1 + 1;
            while k2 < n && skip[k2] {
                k2 += 1;
            }
            if k2 >= n {
                break;
            }
            let (p1, p2, p3) = (pts[k], pts[k1], pts[k2]);
            let area =
                0.5 * ((p1[0] - p3[0]) * (p2[1] - p1[1]) - (p1[0] - p2[0]) * (p3[1] - p1[1])).abs();
            if area < threshold {
                skip[k1] = true;
                k = k2;
                changed = true;
            } else {
                k = k1;
            }
        }
    }
    skip[0] = false;
    skip[n - 1] = false;
    (0..n).filter(|&k| !skip[k]).collect()
}

/// Exports a scenario to GPUDrive's JSON format (the same fields the loader reads).
pub fn scenario_to_json(s: &Scenario) -> Value {
    let objects: Vec<Value> = s
        .objects
        .iter()
        .map(|o| {
            let l = &o.log;
            let mut m = Map::new();
            m.insert(
                "position".into(),
                Value::Array(
                    (0..l.len())
                        .map(|t| json!({"x": l.position[t][0], "y": l.position[t][1], "z": l.z[t]}))
                        .collect(),
                ),
            );
            m.insert("width".into(), json!(o.width));
            m.insert("length".into(), json!(o.length));
            m.insert("height".into(), json!(o.height));
            m.insert("heading".into(), json!(l.heading));
            m.insert(
                "velocity".into(),
                Value::Array(
                    (0..l.len())
                        .map(|t| json!({"x": l.velocity[t][0], "y": l.velocity[t][1]}))
                        .collect(),
                ),
            );
            m.insert("valid".into(), json!(l.valid));
            m.insert(
                "goalPosition".into(),
                json!({"x": o.goal[0], "y": o.goal[1], "z": o.goal_z}),
            );
            m.insert("type".into(), json!(o.kind.as_str()));
            if let Some(id) = o.id {
                m.insert("id".into(), json!(id));
            }
            m.insert("mark_as_expert".into(), json!(o.mark_as_expert));
            Value::Object(m)
        })
        .collect();
    let roads: Vec<Value> = s
        .roads
        .iter()
        .map(|r| {
            let mut m = Map::new();
            m.insert(
                "geometry".into(),
                Value::Array(
                    r.geometry
                        .iter()
                        .zip(&r.z)
                        .map(|(p, z)| json!({"x": p[0], "y": p[1], "z": z}))
                        .collect(),
                ),
            );
            m.insert("type".into(), json!(r.kind.as_str()));
            if let Some(id) = r.map_element_id {
                m.insert("map_element_id".into(), json!(id));
            }
            if let Some(id) = r.id {
                m.insert("id".into(), json!(id));
            }
            Value::Object(m)
        })
        .collect();
    let mut metadata = s.metadata.clone();
    if s.attributes.family != "womd"
        && let Some(m) = metadata.as_object_mut()
        && !m.contains_key("cl4ad_family")
    {
        m.insert("cl4ad_family".into(), json!(s.attributes.family));
    }
    json!({
        "name": s.name,
        "scenario_id": s.scenario_id,
        "objects": objects,
        "roads": roads,
        "tl_states": s.tl_states,
        "metadata": metadata,
    })
}

/// Writes [`scenario_to_json`] to a file.
pub fn write_json_file(s: &Scenario, path: &Path) -> Result<(), ScenarioError> {
    let text = serde_json::to_vec(&scenario_to_json(s)).expect("a Value always serialises");
    std::fs::write(path, text).map_err(|e| ScenarioError::Io {
        path: path.into(),
        source: e,
    })
}
