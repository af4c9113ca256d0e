//! Replay glue: open a trace, recreate and verify its textures, and stream its items into a
//! pipeline sink. Memory stays bounded by one chunk plus the set-up primitives.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use texsim_models::config::{preset, ConfigError, FilterKind, ModelConfig, PRESETS};
use texsim_models::stages::sampler::Wrap;
use texsim_models::stages::setup::SetupInput;
use texsim_pipeline::{EnvSource, MaterialIn, PrimitiveIn, QuadIn, SceneData, ShadingIn, Sink};

use crate::trace::{escape_text, open_trace, TraceChunk, TraceHeader};

/// A model given on the command line: a preset name or a model file path. A path that exists
/// is read as a model file, except that a preset's name is the preset when what exists under
/// that name is not a file (a directory `wide` beside the user's work cannot be a model).
pub fn load_model(spec: &str) -> Result<ModelConfig> {
    let path = Path::new(spec);
    let shadows_preset = !path.is_file() && preset(spec).is_some();
    if path.exists() && !shadows_preset {
        let text = crate::limits::read_text(path, "model file")?;
        // A `base` file is read under the same limits, relative to the file naming it.
        let mut read = |p: &Path| {
            crate::limits::read_text(p, "model file").map_err(|e| ConfigError::Parse {
                path: p.display().to_string(),
                message: format!("{e:#}"),
            })
        };
        let origin = path.display().to_string();
        return Ok(ModelConfig::compose(
            &text,
            &origin,
            path.parent(),
            &mut read,
        )?);
    }
    match preset(spec) {
        Some(m) => Ok(m),
        None => {
            let names: Vec<_> = PRESETS.iter().map(|(n, _)| *n).collect();
            bail!(
                "model `{spec}` is neither a file nor a preset (presets: {})",
                names.join(", ")
            )
        }
    }
}

/// A model with its filter replaced: `kind` and, if given, `max_probes`. The name says so
/// (`d3d11+footprint-16`). Revalidated.
/// The hardware cost of the stages a trace's replay uses: the colour chain, and the effect
/// stages when the scene has them.
pub fn chain_cost(model: &ModelConfig, job: &TraceJob) -> texsim_models::cost::CostTotals {
    let cube = job
        .scene
        .environment
        .as_ref()
        .is_some_and(|e| !e.layout.is_lat_long());
    let chain = if job.scene.has_effects() && cube {
        texsim_models::cost::Chain::ShadedCube
    } else if job.scene.has_effects() {
        texsim_models::cost::Chain::Shaded
    } else {
        texsim_models::cost::Chain::Colour
    };
    texsim_models::cost::model_cost(model, chain).totals
}

/// A probe cap (`--max-probes`) only for the filters that have a probe loop.
pub fn check_probe_cap(kind: FilterKind, max_probes: Option<u32>) -> Result<()> {
    match (kind, max_probes) {
        (FilterKind::Trilinear | FilterKind::Ewa, Some(n)) => anyhow::bail!(
            "--max-probes {n}: the {} filter has no probe loop; the cap applies to \
             --filter footprint and --filter ext",
            format!("{kind:?}").to_lowercase()
        ),
        _ => Ok(()),
    }
}

pub fn with_filter(
    mut model: ModelConfig,
    kind: FilterKind,
    max_probes: Option<u32>,
) -> Result<ModelConfig> {
    model.filter.kind = kind;
    if let Some(n) = max_probes {
        model.filter.max_probes = n;
    }
    let label = match kind {
        FilterKind::Trilinear => "trilinear".to_string(),
        FilterKind::Footprint => format!("footprint-{}", model.filter.max_probes),
        FilterKind::Ext => format!("ext-{}", model.filter.max_probes),
        FilterKind::Ewa => "ewa".to_string(),
    };
    model.name = format!("{}+{label}", model.name);
    model
        .validate()
        .map_err(|e| anyhow::anyhow!("model `{}`: {e}", model.name))?;
    Ok(model)
}

/// The sizes a header declares (frame, textures, bump maps, environment) against the budget,
/// before anything is made.
pub fn check_header_budget(header: &TraceHeader) -> Result<()> {
    crate::limits::check_pixels("the resolution", header.width, header.height)?;
    use crate::limits::MapKind;
    let mut tally = crate::limits::MapTally::default();
    for (i, t) in header.textures.iter().enumerate() {
        tally.add(
            format_args!("texture {i} (`{}`) of the header", escape_text(&t.name)),
            MapKind::Texture,
            t.width,
            t.height,
        )?;
    }
    for b in &header.bump_maps {
        if let Some(t) = header.textures.get(b.texture as usize) {
            tally.add(
                format_args!("bump map `{}` of the header", escape_text(&b.name)),
                MapKind::Bump,
                t.width,
                t.height,
            )?;
        }
    }
    if let Some(e) = &header.environment {
        let what = "the environment map of the header";
        tally.add(what, MapKind::Environment, e.width, e.height)?;
    }
    Ok(())
}

/// Recreate the textures a trace names (paths relative to the trace's directory) and check
/// their content hashes, then assemble the pipeline's scene data. Sizes are checked first (the
/// budget, then each source's size against the header's) so that a stale or absurd texture is
/// refused before it is made.
pub fn scene_data(header: &TraceHeader, trace_dir: &Path) -> Result<SceneData> {
    scene_data_with(header, trace_dir, &[])
}

/// Where a file a trace names is: `path` relative to the trace's directory, else relative to
/// each of `search` in order, else the file's name in each of `search`. Not found: an error that
/// lists every place looked at.
pub fn find_trace_file(
    what: &str,
    path: &str,
    trace_dir: &Path,
    search: &[PathBuf],
) -> Result<PathBuf> {
    let mut tried: Vec<PathBuf> = vec![trace_dir.join(path)];
    let name = Path::new(path).file_name();
    for dir in search {
        tried.push(dir.join(path));
        if let Some(n) = name {
            tried.push(dir.join(n));
        }
    }
    tried.dedup();
    if let Some(found) = tried.iter().find(|p| p.exists()) {
        return Ok(found.clone());
    }
    let places: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
    bail!(
        "{what} file `{path}` not found; looked in: {}{}",
        places.join(", "),
        if search.is_empty() {
            " (`--texture-dir DIR` adds a place to look)"
        } else {
            ""
        }
    )
}

/// [`scene_data`] with a search path for the trace's files (`--texture-dir`): a file texture or
/// environment that is not where the trace says is looked for in each of `search`.
pub fn scene_data_with(
    header: &TraceHeader,
    trace_dir: &Path,
    search: &[PathBuf],
) -> Result<SceneData> {
    check_header_budget(header)?;
    // Each file source located once, then read from where it was found.
    let mut header = header.clone();
    for (i, t) in header.textures.iter_mut().enumerate() {
        if let crate::scene::TextureSpec::File { path }
        | crate::scene::TextureSpec::Gltf { path, .. } = &mut t.source
        {
            let at = format!("texture {i} (`{}`) of the trace", escape_text(&t.name));
            let found = find_trace_file("texture", path, trace_dir, search).context(at)?;
            *path = found.to_string_lossy().into_owned();
        }
    }
    if let Some(e) = &mut header.environment {
        if let crate::scene::EnvSpec::File { path } = &mut e.source {
            let found = find_trace_file("environment", path, trace_dir, search)
                .context("the environment map of the trace")?;
            *path = found.to_string_lossy().into_owned();
        }
    }
    let (header, trace_dir) = (&header, Path::new(""));
    let mut textures = Vec::with_capacity(header.textures.len());
    for (i, t) in header.textures.iter().enumerate() {
        let name = escape_text(&t.name);
        let at = || format!("texture {i} (`{name}`) of the trace");
        let [w, h] = t.source.probe_size(trace_dir).with_context(at)?;
        if [w, h] != [t.width, t.height] {
            bail!(
                "texture {i} (`{name}`) is stale: it is now {w}x{h}, but the trace was recorded with {}x{} and hash {:016x}; re-record the trace",
                t.width,
                t.height,
                t.content_hash
            );
        }
        let tex =
            crate::scene::load_texture(&t.source, trace_dir, t.format, t.color_space, t.flip_v)
                .with_context(at)?;
        let hash = tex.content_hash();
        if hash != t.content_hash || tex.width() != t.width || tex.height() != t.height {
            bail!(
                "texture {i} (`{name}`) is stale: it is now {}x{} with hash {hash:016x}, but the trace was recorded with {}x{} and hash {:016x}; re-record the trace",
                tex.width(),
                tex.height(),
                t.width,
                t.height,
                t.content_hash
            );
        }
        textures.push(tex);
    }
    let materials = header
        .materials
        .iter()
        .map(|m| MaterialIn {
            texture: m.texture as usize,
            wrap: Wrap {
                u: m.wrap_u,
                v: m.wrap_v,
            },
            shading: m.shading.map(|s| ShadingIn {
                bump: s.bump.map(|b| b as usize),
                bump_wrap: Wrap {
                    u: s.bump_wrap_u,
                    v: s.bump_wrap_v,
                },
                frame: s.frame,
                main_direction: s.main_direction,
                lighting: s.lighting,
            }),
        })
        .collect();
    let bump_fields = header
        .bump_maps
        .iter()
        .map(|b| {
            crate::scene::bump_field(&textures[b.texture as usize], b.kind, b.strength)
                .with_context(|| format!("bump map `{}` of the trace", escape_text(&b.name)))
        })
        .collect::<Result<Vec<_>>>()?;
    let environment = match &header.environment {
        Some(e) => {
            let stale = |now: String| {
                anyhow::anyhow!(
                    "the environment map is stale: it is now {now}, but the trace was recorded with {}x{} and hash {:016x}; re-record the trace",
                    e.width,
                    e.height,
                    e.content_hash
                )
            };
            let [pw, ph] = e
                .source
                .probe_size(trace_dir)
                .context("the environment map of the trace")?;
            if [pw, ph] != [e.width, e.height] {
                return Err(stale(format!("{pw}x{ph}")));
            }
            let (w, h, rgb) = e
                .source
                .load(trace_dir)
                .context("the environment map of the trace")?;
            let hash = crate::scene::env_hash(w, h, &rgb);
            if hash != e.content_hash || w != e.width || h != e.height {
                return Err(stale(format!("{w}x{h} with hash {hash:016x}")));
            }
            Some(EnvSource {
                width: w,
                height: h,
                rgb,
                layout: e.layout,
            })
        }
        None => None,
    };
    let data = SceneData {
        width: header.width,
        height: header.height,
        background: header.background,
        textures,
        materials,
        bump_fields,
        environment,
        maps: Default::default(),
    };
    data.validate()?;
    Ok(data)
}

/// Quads handed to a sink at once (at least; up to a chunk more): 16 bytes each.
const QUADS_PER_BATCH: usize = 1 << 15;

/// An opened trace: its header and the data the pipeline needs.
pub struct TraceJob {
    pub path: PathBuf,
    pub header: TraceHeader,
    pub scene: SceneData,
}

impl TraceJob {
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_with(path, &[])
    }

    /// [`open`](Self::open) with a search path for the trace's texture files (`--texture-dir`).
    pub fn open_with(path: &Path, texture_dirs: &[PathBuf]) -> Result<Self> {
        let reader =
            open_trace(path).with_context(|| format!("cannot read trace {}", path.display()))?;
        let header = reader.header().clone();
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let scene = scene_data_with(&header, &dir, texture_dirs)
            .with_context(|| format!("trace {}", path.display()))?;
        Ok(TraceJob {
            path: path.to_path_buf(),
            header,
            scene,
        })
    }

    /// Stream every item of the trace into `sink` (the trace is re-read and re-verified).
    pub fn run(&self, sink: &mut dyn Sink) -> Result<()> {
        let mut reader = open_trace(&self.path)
            .with_context(|| format!("cannot read trace {}", self.path.display()))?;
        let ctx = || format!("trace {}", self.path.display());
        let shading = self.header.effects.shading;
        let mut prims = Vec::new();
        // Quads are handed to the sink in batches of several chunks: a parallel sink splits a
        // batch into tasks and waits for all of them at its end, so fewer, longer batches keep
        // every worker busy (a 4096-quad chunk is only 16 tasks). A batch is bounded, so memory
        // still does not grow with the trace, and it is flushed before a primitive chunk: the
        // sink sees every item in trace order.
        let mut quads = Vec::new();
        while let Some(chunk) = reader.next_chunk().with_context(ctx)? {
            match chunk {
                TraceChunk::Primitives(ps) => {
                    if !quads.is_empty() {
                        sink.quads(&quads).with_context(ctx)?;
                        quads.clear();
                    }
                    // One chunk at a time, as the quads: the sink may set them up in parallel.
                    prims.clear();
                    prims.extend(ps.iter().map(|p| PrimitiveIn {
                        material: p.material,
                        setup: SetupInput {
                            clip: p.vertices.map(|v| v.clip),
                            uv: p.vertices.map(|v| v.uv),
                        },
                        geom: shading.then(|| p.vertices.map(|v| v.geom)),
                    }));
                    sink.primitives(&prims).with_context(ctx)?;
                }
                TraceChunk::Quads(qs) => {
                    quads.extend(qs.iter().map(|q| QuadIn {
                        x: q.x as u32,
                        y: q.y as u32,
                        coverage: q.coverage,
                        primitive: q.primitive,
                    }));
                    if quads.len() >= QUADS_PER_BATCH {
                        sink.quads(&quads).with_context(ctx)?;
                        quads.clear();
                    }
                }
            }
        }
        if !quads.is_empty() {
            sink.quads(&quads).with_context(ctx)?;
        }
        Ok(())
    }
}
