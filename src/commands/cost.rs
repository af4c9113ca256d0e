//! `texsim cost`: the hardware cost of a model, stage by stage and unit by unit
//! (`docs/cost-model.md`).

use texsim_models::config::ModelConfig;
use texsim_models::cost::{model_cost, Chain, CostReport, CostTotals};
use texsim_models::stages::cube::EnvLayout;

/// What `cost` prints: every stage of the shaded chain, and the totals of both chains.
#[derive(serde::Serialize)]
pub struct CostOutput {
    pub model: String,
    pub filter: String,
    /// The environment layout the effect stages are priced with (`lat-long` or `cube`).
    pub environment: EnvLayout,
    /// The whole unit with the effect stages.
    pub report: CostReport,
    /// The colour chain alone (what an unshaded scene uses).
    pub colour: CostTotals,
}

/// The cost of `model`, its effect stages with an environment laid out as `layout` (a cube
/// map's lookup replaces the latitude-longitude angles: `EnvUnit::cube_datapath`).
pub fn cost(model: &ModelConfig, layout: EnvLayout) -> CostOutput {
    let shaded = match layout {
        EnvLayout::LatLong => Chain::Shaded,
        EnvLayout::Cube => Chain::ShadedCube,
    };
    CostOutput {
        model: model.name.clone(),
        filter: format!("{:?}", model.filter.kind).to_lowercase(),
        environment: layout,
        report: model_cost(model, shaded),
        colour: model_cost(model, Chain::Colour).totals,
    }
}

/// The table: one line per unit (its parts summed), a line per stage, the totals.
pub fn render(out: &CostOutput) -> String {
    let environment = match out.environment {
        EnvLayout::LatLong => "a latitude-longitude environment",
        EnvLayout::Cube => "a cube-map environment",
    };
    let mut s = format!(
        "hardware cost of {} (filter {}, effect stages with {environment}): gate equivalents (GE) of logic and registers, storage bits of tables, caches and FIFOs\n\n",
        out.model, out.filter
    );
    s.push_str(&format!(
        "{:<10} {:<22} {:>12} {:>12} {:>10}  operators\n",
        "stage", "unit", "GE", "storage", "reg bits"
    ));
    for st in &out.report.stages {
        // Units in order of first appearance, their parts summed.
        let mut units: Vec<(String, f64, u64, u64, Vec<String>)> = Vec::new();
        for p in &st.parts {
            let i = match units.iter().position(|u| u.0 == p.part.unit) {
                Some(i) => i,
                None => {
                    units.push((p.part.unit.clone(), 0.0, 0, 0, Vec::new()));
                    units.len() - 1
                }
            };
            let u = &mut units[i];
            u.1 += p.gates;
            u.2 += p.storage_bits;
            u.3 += p.part.op.register_bits() * p.part.count;
            u.4.push(format!("{}×{}", p.part.count, p.part.op.describe()));
        }
        for (unit, gates, storage, regs, ops) in &units {
            let mut ops = ops.join(", ");
            if ops.chars().count() > 60 {
                ops = ops.chars().take(57).collect::<String>() + "...";
            }
            s.push_str(&format!(
                "{:<10} {:<22} {:>12.0} {:>12} {:>10}  {}\n",
                st.stage, unit, gates, storage, regs, ops
            ));
        }
        s.push_str(&format!(
            "{:<10} {:<22} {:>12.0} {:>12} {:>10}\n\n",
            st.stage, "= stage", st.gates, st.storage_bits, st.register_bits
        ));
    }
    let t = &out.report.totals;
    let c = &out.colour;
    s.push_str(&format!(
        "{:<33} {:>12.0} {:>12} {:>10}\n",
        "total, colour chain", c.gates, c.storage_bits, c.register_bits
    ));
    s.push_str(&format!(
        "{:<33} {:>12.0} {:>12} {:>10}\n",
        "total, with the effect stages", t.gates, t.storage_bits, t.register_bits
    ));
    if t.filter_unpriced {
        s.push_str(
            "\nnot priced: the ewa colour filter (a float reference, no fixed-point model); the filter\n\
             stage above is the trilinear datapath the bump and environment fetches use\n",
        );
    }
    s
}
