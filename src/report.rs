//! The one reporter of counters: any counters tree (a `Serialize` struct, as the stats JSON
//! writes it) printed as one aligned line per counter, its dotted name, its value and its value
//! per fragment. The tree decides what is shown (a stage that did not run is not in it), so a
//! new counter is printed without an edit here.

use serde::de::{DeserializeSeed, Deserializer, IgnoredAny, MapAccess, SeqAccess, Visitor};
use serde::Serialize;

/// The leaves of a counters tree: (dotted name, value), in the tree's own order (the order of
/// the struct fields, as the stats JSON has them).
pub fn leaves(tree: &impl Serialize) -> Vec<(String, f64)> {
    let mut out = Vec::new();
    let json = serde_json::to_string(tree).unwrap_or_default();
    let mut de = serde_json::Deserializer::from_str(&json);
    let _ = Leaves {
        prefix: String::new(),
        out: &mut out,
    }
    .deserialize(&mut de);
    out
}

/// Walks a JSON document, collecting its numeric leaves under their dotted paths.
struct Leaves<'a> {
    prefix: String,
    out: &'a mut Vec<(String, f64)>,
}

impl<'de> DeserializeSeed<'de> for Leaves<'_> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Leaves<'_> {
    type Value = ();

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a counters tree")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        while let Some(key) = map.next_key::<String>()? {
            let prefix = if self.prefix.is_empty() {
                key
            } else {
                format!("{}.{key}", self.prefix)
            };
            map.next_value_seed(Leaves {
                prefix,
                out: &mut *self.out,
            })?;
        }
        Ok(())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while seq.next_element::<IgnoredAny>()?.is_some() {}
        Ok(())
    }

    fn visit_u64<E>(self, v: u64) -> Result<(), E> {
        self.out.push((self.prefix, v as f64));
        Ok(())
    }
    fn visit_i64<E>(self, v: i64) -> Result<(), E> {
        self.out.push((self.prefix, v as f64));
        Ok(())
    }
    fn visit_f64<E>(self, v: f64) -> Result<(), E> {
        self.out.push((self.prefix, v));
        Ok(())
    }
    fn visit_bool<E>(self, _: bool) -> Result<(), E> {
        Ok(())
    }
    fn visit_str<E>(self, _: &str) -> Result<(), E> {
        Ok(())
    }
    fn visit_unit<E>(self) -> Result<(), E> {
        Ok(())
    }
}

/// Print a counters tree, `per` the denominator of the last column (fragments), indented.
pub fn print_counters(tree: &impl Serialize, per: u64) -> anyhow::Result<()> {
    let rows = leaves(tree);
    let width = rows.iter().map(|(n, _)| n.len()).max().unwrap_or(0).max(7);
    crate::say!(
        "  {:<width$} {:>14} {:>14}",
        "counter",
        "value",
        "per fragment"
    );
    for (name, value) in &rows {
        let per_fragment = value / per.max(1) as f64;
        crate::say!("  {name:<width$} {value:>14} {per_fragment:>14.3}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_counter_of_the_tree_is_a_leaf_under_its_dotted_name() {
        let mut c = texsim_pipeline::Counters::default();
        c.setup.primitives = 3;
        c.sampler.work.texel_reads = 40;
        c.sampler.probe_histogram.record(2);
        let rows = leaves(&c);
        let get = |n: &str| rows.iter().find(|(k, _)| k == n).map(|(_, v)| *v);
        assert_eq!(get("setup.primitives"), Some(3.0));
        assert_eq!(get("sampler.texel_reads"), Some(40.0));
        assert_eq!(get("sampler.probe_histogram.2"), Some(1.0));
        // A stage that did not run is not in the tree.
        assert!(rows.iter().all(|(k, _)| !k.starts_with("effects")));
    }
}
