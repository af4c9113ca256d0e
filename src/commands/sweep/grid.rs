//! Grid files: a base model, lists of values per dotted model key, and optional exclusions;
//! expanded into the run set (the cartesian product in grid order, minus what the model
//! validation refuses).
//!
//! ```toml
//! base = "d3d11"                      # preset name or model file (relative to the grid file)
//! set = ["timing.l1.ways=8"]          # optional fixed overrides of the base
//! [values]                            # the swept keys, in this order (the last varies fastest)
//! "filter.kind" = ["trilinear", "footprint"]
//! "filter.max_probes" = [1, 2, 4, 8, 16]
//! [[exclude]]                         # optional: drop combinations matching every entry
//! "filter.kind" = "trilinear"
//! "filter.max_probes" = [2, 4, 8, 16]
//! ```
//!
//! One key is not a model key: `"trace.order" = ["scanline", "tiled", "morton"]` sweeps the
//! fragment order of the traces (the sweep records the traces it needs from their scenes). It
//! takes its place in the product like any key; the models of combinations that differ only in
//! it are the same model.

use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;
use texsim_models::config::{ConfigError, FilterKind, ModelConfig};

use crate::replay::load_model;
use crate::trace::FragmentOrder;

/// The grid key that sweeps the traces' fragment order: not a model key.
pub const ORDER_KEY: &str = "trace.order";

/// Whether a grid key is a property of the traces (`trace.*`), not a model key.
pub fn is_trace_key(key: &str) -> bool {
    key == "trace" || key.starts_with("trace.")
}

/// A fragment order's name, as in a trace header and a grid.
pub fn order_name(o: FragmentOrder) -> &'static str {
    match o {
        FragmentOrder::Scanline => "scanline",
        FragmentOrder::Tiled => "tiled",
        FragmentOrder::Morton => "morton",
    }
}

/// A `trace.order` value as a fragment order.
pub fn order_value(v: &toml::Value) -> Result<FragmentOrder> {
    let bad = || {
        anyhow!("key `{ORDER_KEY}` = {v}: unknown fragment order, expected one of `scanline`, `tiled`, `morton`")
    };
    let s = v.as_str().ok_or_else(bad)?;
    serde_json::from_value(serde_json::Value::String(s.to_string())).map_err(|_| bad())
}

/// A parsed and checked grid.
#[derive(Clone, Debug)]
pub struct Grid {
    pub path: PathBuf,
    /// The `base` as written (preset name or file).
    pub base_spec: String,
    pub description: String,
    /// Fixed overrides applied to the base before the swept keys.
    pub set: Vec<String>,
    /// The base model with `set` applied.
    pub base: ModelConfig,
    /// The swept keys in file order, each with its values.
    pub keys: Vec<GridKey>,
    /// Exclusion rules: a combination matching every (key index, allowed values) of a rule is
    /// dropped.
    pub exclude: Vec<Vec<(usize, Vec<toml::Value>)>>,
    /// Fingerprint of everything that decides the run set and the models (hex).
    pub hash: String,
    /// The index of the `trace.order` key among `keys`, if the grid sweeps the fragment order.
    pub order_key: Option<usize>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct GridKey {
    pub key: String,
    pub values: Vec<toml::Value>,
}

/// One model of the grid that passed validation.
#[derive(Clone, Debug)]
pub struct ModelSpec {
    /// Index of the combination in the full cartesian product.
    pub combo: usize,
    /// One value per grid key.
    pub values: Vec<toml::Value>,
    pub model: ModelConfig,
    /// Stable fingerprint of the complete model (hex).
    pub fingerprint: String,
    /// Fingerprint of the model's functional part (`ModelConfig::functional_part`): runs of
    /// the same trace with the same one share their image, compare and quality.
    pub functional: String,
}

/// A combination that is not run, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Skipped {
    pub combo: usize,
    pub values: Vec<toml::Value>,
    pub reason: String,
}

/// 64-bit FNV-1a: a stable hash for run ids and fingerprints (not for security).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    fnv1a_update(FNV1A_START, bytes)
}

/// The FNV-1a state before any byte.
pub const FNV1A_START: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a continued over more bytes (to hash a file in pieces).
pub fn fnv1a_update(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The canonical text of a model: its TOML with the name and description blanked, so that two
/// ways of spelling the same model give the same fingerprint.
pub fn model_fingerprint(model: &ModelConfig) -> Result<String> {
    let mut m = model.clone();
    m.name = String::new();
    m.description = String::new();
    let text = toml::to_string(&m).context("serializing a model")?;
    Ok(format!("{:016x}", fnv1a(text.as_bytes())))
}

/// A value as shown in a CSV cell or a plot label: strings bare, everything else as TOML.
pub fn display_value(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A grid value as JSON (for the JSON output and the journal).
pub fn value_to_json(v: &toml::Value) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

// ---------------------------------------------------------------------------------------------
// Parsing, keeping the order of the keys as written.

/// A TOML node with tables kept in document order.
enum Node {
    Table(Vec<(String, Node)>),
    Leaf(toml::Value),
}

impl<'de> Deserialize<'de> for Node {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Node;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a TOML value or table")
            }
            fn visit_bool<E: de::Error>(self, v: bool) -> std::result::Result<Node, E> {
                Ok(Node::Leaf(toml::Value::Boolean(v)))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> std::result::Result<Node, E> {
                Ok(Node::Leaf(toml::Value::Integer(v)))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> std::result::Result<Node, E> {
                i64::try_from(v)
                    .map(|v| Node::Leaf(toml::Value::Integer(v)))
                    .map_err(|_| E::custom("integer out of range"))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> std::result::Result<Node, E> {
                Ok(Node::Leaf(toml::Value::Float(v)))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> std::result::Result<Node, E> {
                Ok(Node::Leaf(toml::Value::String(v.to_string())))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> std::result::Result<Node, A::Error> {
                let mut out = Vec::new();
                while let Some(v) = a.next_element::<toml::Value>()? {
                    out.push(v);
                }
                Ok(Node::Leaf(toml::Value::Array(out)))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> std::result::Result<Node, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = a.next_entry::<String, Node>()? {
                    out.push((k, v));
                }
                Ok(Node::Table(out))
            }
        }
        d.deserialize_any(V)
    }
}

/// Flatten nested tables into dotted keys (`filter.kind = [..]` unquoted is the same key as
/// `"filter.kind" = [..]`), in document order.
fn flatten(prefix: &str, node: Node, out: &mut Vec<(String, toml::Value)>) {
    match node {
        Node::Leaf(v) => out.push((prefix.to_string(), v)),
        Node::Table(entries) => {
            for (k, v) in entries {
                let key = if prefix.is_empty() {
                    k
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, v, out);
            }
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    base: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    set: Vec<String>,
    values: Node,
    #[serde(default)]
    exclude: Vec<Node>,
}

fn as_list(v: toml::Value) -> Vec<toml::Value> {
    match v {
        toml::Value::Array(a) => a,
        other => vec![other],
    }
}

fn override_string(key: &str, value: &toml::Value) -> String {
    format!("{key}={value}")
}

impl Grid {
    pub fn load(path: &Path) -> Result<Grid> {
        let text = crate::limits::read_text(path, "grid")?;
        Grid::from_toml_str(&text, path)
    }

    /// Parse and check a grid: every key is applied alone to the base model with each of its
    /// values, so that a misspelt key or a value of the wrong type is refused here, naming the
    /// key, before anything runs.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Grid> {
        let name = path.display().to_string();
        let file: GridFile =
            toml::from_str(text).map_err(|e| anyhow!("grid {name}: {}", e.message()))?;
        // The base: a preset, or a model file relative to the grid file (or the working dir).
        let dir = path.parent().unwrap_or(Path::new(""));
        let rel = dir.join(&file.base);
        let base_spec = if rel.exists() && !Path::new(&file.base).exists() {
            rel.display().to_string()
        } else {
            file.base.clone()
        };
        let mut base = load_model(&base_spec).with_context(|| format!("grid {name}: base"))?;
        if !file.set.is_empty() {
            base = base
                .with_overrides(&file.set)
                .with_context(|| format!("grid {name}: `set`"))?;
        }

        let mut flat = Vec::new();
        match file.values {
            Node::Table(_) => flatten("", file.values, &mut flat),
            Node::Leaf(_) => bail!("grid {name}: `values` must be a table of dotted keys"),
        }
        if flat.is_empty() {
            bail!("grid {name}: `values` names no key");
        }
        let mut keys: Vec<GridKey> = Vec::new();
        for (key, v) in flat {
            if keys.iter().any(|k| k.key == key) {
                bail!("grid {name}: key `{key}` is given twice");
            }
            let values = as_list(v);
            if values.is_empty() {
                bail!("grid {name}: key `{key}` has no values");
            }
            for (i, a) in values.iter().enumerate() {
                if values[..i].contains(a) {
                    bail!("grid {name}: key `{key}` lists the value {a} twice");
                }
            }
            keys.push(GridKey { key, values });
        }
        for k in &keys {
            if is_trace_key(&k.key) {
                check_trace_key(k).with_context(|| format!("grid {name}"))?;
            } else {
                check_key(&base, k).with_context(|| format!("grid {name}"))?;
            }
        }
        let order_key = keys.iter().position(|k| k.key == ORDER_KEY);

        let mut exclude = Vec::new();
        for (n, rule) in file.exclude.into_iter().enumerate() {
            let mut flat = Vec::new();
            match rule {
                Node::Table(_) => flatten("", rule, &mut flat),
                Node::Leaf(_) => bail!("grid {name}: exclude rule {} is not a table", n + 1),
            }
            if flat.is_empty() {
                bail!("grid {name}: exclude rule {} is empty", n + 1);
            }
            let mut r = Vec::new();
            for (key, v) in flat {
                let idx = keys.iter().position(|k| k.key == key).ok_or_else(|| {
                    anyhow!(
                        "grid {name}: exclude rule {} names key `{key}`, which is not swept in `values`",
                        n + 1
                    )
                })?;
                r.push((idx, as_list(v)));
            }
            exclude.push(r);
        }

        let mut canon = format!("texsim-sweep-grid/1\nbase {}\n", model_fingerprint(&base)?);
        for k in &keys {
            let vals: Vec<String> = k.values.iter().map(|v| v.to_string()).collect();
            canon.push_str(&format!("key {} = [{}]\n", k.key, vals.join(", ")));
        }
        for r in &exclude {
            for (i, vals) in r {
                let vals: Vec<String> = vals.iter().map(|v| v.to_string()).collect();
                canon.push_str(&format!(
                    "exclude {} in [{}]; ",
                    keys[*i].key,
                    vals.join(", ")
                ));
            }
            canon.push('\n');
        }
        Ok(Grid {
            path: path.to_path_buf(),
            base_spec: file.base,
            description: file.description,
            set: file.set,
            base,
            keys,
            exclude,
            hash: format!("{:016x}", fnv1a(canon.as_bytes())),
            order_key,
        })
    }

    /// Number of combinations in the full cartesian product (saturating: a product beyond
    /// `usize` is refused by the sweep's budget anyway).
    pub fn combinations(&self) -> usize {
        self.keys
            .iter()
            .fold(1usize, |n, k| n.saturating_mul(k.values.len()))
    }

    /// The values of combination `i` (grid order: the first key varies slowest).
    pub fn combination(&self, mut i: usize) -> Vec<toml::Value> {
        let mut out = vec![toml::Value::Boolean(false); self.keys.len()];
        for (slot, k) in self.keys.iter().enumerate().rev() {
            out[slot] = k.values[i % k.values.len()].clone();
            i /= k.values.len();
        }
        out
    }

    /// The `key=VALUE` overrides of a combination.
    pub fn overrides(&self, values: &[toml::Value]) -> Vec<String> {
        self.keys
            .iter()
            .zip(values)
            .map(|(k, v)| override_string(&k.key, v))
            .collect()
    }

    /// The `key=VALUE` overrides of a combination's model: its model keys (not `trace.order`).
    pub fn model_overrides(&self, values: &[toml::Value]) -> Vec<String> {
        self.keys
            .iter()
            .zip(values)
            .filter(|(k, _)| !is_trace_key(&k.key))
            .map(|(k, v)| override_string(&k.key, v))
            .collect()
    }

    /// The fragment order a combination's traces are run in (`trace.order`); `None` when the
    /// grid does not sweep it (each trace as it was recorded).
    pub fn order_of(&self, values: &[toml::Value]) -> Option<FragmentOrder> {
        let v = &values[self.order_key?];
        // Checked when the grid was loaded.
        order_value(v).ok()
    }

    /// The model of one combination, or why it is skipped.
    pub fn model_of(&self, combo: usize) -> Result<std::result::Result<ModelSpec, Skipped>> {
        let values = self.combination(combo);
        let skip = |reason: String| Skipped {
            combo,
            values: values.clone(),
            reason,
        };
        if let Some(n) = self.exclude.iter().position(|rule| {
            rule.iter()
                .all(|(i, allowed)| allowed.contains(&values[*i]))
        }) {
            return Ok(Err(skip(format!(
                "excluded by the grid's exclude rule {}",
                n + 1
            ))));
        }
        Ok(
            match self.base.with_overrides(&self.model_overrides(&values)) {
                Ok(mut model) => {
                    if model.filter.kind == FilterKind::Ewa {
                        return Ok(Err(skip(
                            "`filter.kind` = ewa has no fixed-point model (float reference only)"
                                .into(),
                        )));
                    }
                    model.name = format!("{}+sweep", self.base.name);
                    let fingerprint = model_fingerprint(&model)?;
                    let functional = model_fingerprint(&model.functional_part())?;
                    Ok(ModelSpec {
                        combo,
                        values,
                        model,
                        fingerprint,
                        functional,
                    })
                }
                Err(ConfigError::Invalid { key, message, .. }) => {
                    let sep = if message.starts_with('=') { " " } else { ": " };
                    Err(skip(format!("`{key}`{sep}{message}")))
                }
                Err(e) => Err(skip(e.to_string())),
            },
        )
    }

    /// Expand the whole product into the models to run (in grid order) and the combinations
    /// skipped; refuses a value the validation refuses in every combination.
    pub fn expand(&self) -> Result<(Vec<ModelSpec>, Vec<Skipped>)> {
        let mut models = Vec::new();
        let mut skipped = Vec::new();
        for combo in 0..self.combinations() {
            match self.model_of(combo)? {
                Ok(m) => models.push(m),
                Err(s) => skipped.push(s),
            }
        }
        // A value that the validation refuses in every combination is a mistake in the grid
        // (a value only ever excluded by a rule is not). With no valid model at all, the
        // caller reports the reasons instead.
        for (ki, k) in self.keys.iter().enumerate().filter(|_| !models.is_empty()) {
            for v in &k.values {
                if models.iter().any(|m| &m.values[ki] == v) {
                    continue;
                }
                let refused = skipped
                    .iter()
                    .find(|s| &s.values[ki] == v && !s.reason.starts_with("excluded by"));
                if let Some(s) = refused {
                    bail!(
                        "grid {}: key `{}` = {v} is refused in every combination ({})",
                        self.path.display(),
                        k.key,
                        s.reason
                    );
                }
            }
        }
        Ok((models, skipped))
    }

    /// Values of a combination by key, as JSON.
    pub fn values_json(&self, values: &[toml::Value]) -> Vec<(String, serde_json::Value)> {
        self.keys
            .iter()
            .zip(values)
            .map(|(k, v)| (k.key.clone(), value_to_json(v)))
            .collect()
    }
}

/// A `trace.*` key: only `trace.order`, with fragment orders as values.
fn check_trace_key(k: &GridKey) -> Result<()> {
    if k.key != ORDER_KEY {
        bail!(
            "key `{}` is not a model key, and the only trace key is `{ORDER_KEY}` (the fragment order)",
            k.key
        );
    }
    for v in &k.values {
        order_value(v)?;
    }
    Ok(())
}

/// Apply one key alone to the base with each of its values. A parse error (unknown key, wrong
/// type, unknown name) refuses the grid; a validation error may depend on the other keys (a
/// probe cap of 3 is fine for `ext` but not for `footprint`), so it only skips combinations.
fn check_key(base: &ModelConfig, k: &GridKey) -> Result<()> {
    let parts: Vec<&str> = k.key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        bail!("key `{}` is not a dotted model key", k.key);
    }
    // The parents must be tables of the model (or absent optional tables).
    let root = toml::Table::try_from(base).context("serializing the base model")?;
    let mut table = &root;
    for (i, part) in parts[..parts.len() - 1].iter().enumerate() {
        match table.get(*part) {
            Some(toml::Value::Table(t)) => table = t,
            Some(_) => bail!(
                "key `{}`: `{}` is a value, not a table",
                k.key,
                parts[..=i].join(".")
            ),
            None => break,
        }
    }
    for v in &k.values {
        match base.with_overrides(&[override_string(&k.key, v)]) {
            Ok(_) | Err(ConfigError::Invalid { .. }) => {}
            Err(ConfigError::Parse { message, .. }) => {
                let message = message.split_whitespace().collect::<Vec<_>>().join(" ");
                bail!("key `{}` = {v}: {message}", k.key)
            }
            Err(e) => bail!("key `{}` = {v}: {e}", k.key),
        }
    }
    Ok(())
}
