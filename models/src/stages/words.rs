//! Test vectors: a stage's fixed-point input and output as words of fields, at the exact widths
//! of the model, for a hardware testbench (`docs/rtl.md`).
//!
//! Every stage lists the fields of its input and of its output through [`Fields`]
//! (`Stage::input_fields`, `Stage::output_fields`): a name, what the field holds, and the raw
//! value by mutable reference, so that one listing serves three visitors: the [`Layout`] (names,
//! widths, offsets, formats, resolved once from the model), the [`Encoder`] (a value into a
//! word) and the [`Decoder`] (a word back into a value). A stage lists the same fields in the
//! same order whatever the values.
//!
//! A word is a bit string: the first field listed sits at bit 0, each next field above the
//! previous one, signed fields in two's complement at their width. As text it is hexadecimal,
//! most significant digit first, ⌈width/4⌉ digits: the layout Verilog's `$readmemh` reads into
//! a `reg [W-1:0]`.

use std::fmt::{self, Write as _};

use serde::Serialize;

use crate::config::ModelConfig;
use crate::fixed::Format;

/// What a field of a word holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldKind {
    /// A fixed-point number in the format at model key `key` (its int, fraction and sign bits).
    Fixed { key: &'static str },
    /// An unsigned integer of `bits` bits (a level, a probe count, an RGBA8 channel).
    Uint { bits: u32 },
    /// One bit.
    Flag,
    /// An IEEE binary32 number from the trace, as its 32 bits.
    Binary32,
}

/// What a stage lists its fields to. `raw` is the field's value as an integer (a flag is 0 or
/// 1, a binary32 its bits); a visitor may read it (layout, encoder) or replace it (decoder).
pub trait Fields {
    fn field(&mut self, name: fmt::Arguments<'_>, kind: FieldKind, raw: &mut i64);

    /// A fixed-point number at the format of model key `key`.
    fn num(&mut self, name: fmt::Arguments<'_>, key: &'static str, raw: &mut i64) {
        self.field(name, FieldKind::Fixed { key }, raw);
    }

    /// Numbers of one format, named `name[i]`.
    fn nums(&mut self, name: fmt::Arguments<'_>, key: &'static str, raws: &mut [i64]) {
        for (i, r) in raws.iter_mut().enumerate() {
            self.num(format_args!("{name}[{i}]"), key, r);
        }
    }

    /// An unsigned integer of `bits` bits.
    fn uint(&mut self, name: fmt::Arguments<'_>, bits: u32, v: &mut u32) {
        let mut r = *v as i64;
        self.field(name, FieldKind::Uint { bits }, &mut r);
        *v = r as u32;
    }

    fn flag(&mut self, name: fmt::Arguments<'_>, v: &mut bool) {
        let mut r = *v as i64;
        self.field(name, FieldKind::Flag, &mut r);
        *v = r != 0;
    }

    fn binary32(&mut self, name: fmt::Arguments<'_>, v: &mut f32) {
        let mut r = v.to_bits() as i64;
        self.field(name, FieldKind::Binary32, &mut r);
        *v = f32::from_bits(r as u32);
    }

    /// Binary32 numbers, named `name[i]`.
    fn binary32s(&mut self, name: fmt::Arguments<'_>, vs: &mut [f32]) {
        for (i, v) in vs.iter_mut().enumerate() {
            self.binary32(format_args!("{name}[{i}]"), v);
        }
    }

    /// RGBA8 levels, named `name[i]`.
    fn levels(&mut self, name: fmt::Arguments<'_>, vs: &mut [u8]) {
        for (i, v) in vs.iter_mut().enumerate() {
            let mut w = *v as u32;
            self.uint(format_args!("{name}[{i}]"), 8, &mut w);
            *v = w as u8;
        }
    }
}

/// One field of a word, as the vectors' description lists it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Field {
    pub name: String,
    /// Bit offset of the field's least significant bit in the word.
    pub offset: u32,
    pub width: u32,
    /// Two's complement.
    pub signed: bool,
    /// Fraction bits of a fixed-point field.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frac_bits: Option<u32>,
    /// The model key of its format.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key: Option<String>,
    /// `fixed`, `uint`, `flag` or `binary32`.
    pub kind: &'static str,
}

impl Field {
    /// Whether `raw` is representable in the field.
    fn holds(&self, raw: i64) -> bool {
        if self.signed {
            let half = 1i64 << (self.width - 1);
            (-half..half).contains(&raw)
        } else {
            raw >= 0 && (self.width >= 63 || raw < 1i64 << self.width)
        }
    }

    /// The number a raw value of the field stands for.
    pub fn value(&self, raw: i64) -> f64 {
        match (self.kind, self.frac_bits) {
            ("binary32", _) => f32::from_bits(raw as u32) as f64,
            (_, Some(f)) => raw as f64 / (f as f64).exp2(),
            _ => raw as f64,
        }
    }
}

/// The fields of one word, resolved against a model.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Layout {
    /// Bits of the word.
    pub width: u32,
    pub fields: Vec<Field>,
}

/// A word that does not fit its layout, or a key the model lacks.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct WordError(pub String);

impl Layout {
    /// The layout a stage's listing gives, its fixed-point formats read from `model` (`list`
    /// lists a value's fields; the values do not matter).
    pub fn of(model: &ModelConfig, list: impl FnOnce(&mut dyn Fields)) -> Result<Self, WordError> {
        let table = toml::Value::try_from(model).map_err(|e| WordError(e.to_string()))?;
        let mut b = LayoutBuilder {
            model: &table,
            layout: Layout {
                width: 0,
                fields: Vec::new(),
            },
            error: None,
        };
        list(&mut b);
        match b.error {
            Some(e) => Err(e),
            None => Ok(b.layout),
        }
    }

    /// Hexadecimal digits of a word.
    pub fn digits(&self) -> usize {
        self.width.div_ceil(4).max(1) as usize
    }

    /// The word of a value, appended to `out` as hexadecimal digits.
    pub fn encode(
        &self,
        out: &mut String,
        list: impl FnOnce(&mut dyn Fields),
    ) -> Result<(), WordError> {
        let mut e = Encoder {
            layout: self,
            next: 0,
            bits: vec![0; (self.width as usize).div_ceil(64).max(1)],
            error: None,
        };
        list(&mut e);
        if let Some(err) = e.error {
            return Err(err);
        }
        if e.next != self.fields.len() {
            return Err(WordError(format!(
                "{} fields listed, the layout has {}",
                e.next,
                self.fields.len()
            )));
        }
        write_hex(out, &e.bits, self.digits());
        Ok(())
    }

    /// Parse a line of hexadecimal digits into the word's bits (limbs of 64, lowest first).
    pub fn parse(&self, line: &str) -> Result<Vec<u64>, WordError> {
        let line = line.trim();
        if line.len() != self.digits() {
            return Err(WordError(format!(
                "`{line}` has {} hex digits, the word has {} ({} bits)",
                line.len(),
                self.digits(),
                self.width
            )));
        }
        let mut bits = vec![0u64; (self.width as usize).div_ceil(64).max(1)];
        for (i, ch) in line.bytes().rev().enumerate() {
            let d = (ch as char)
                .to_digit(16)
                .ok_or_else(|| WordError(format!("`{line}` is not hexadecimal")))?
                as u64;
            let bit = i * 4;
            if d != 0 && bit + (64 - d.leading_zeros() as usize) > self.width as usize {
                return Err(WordError(format!(
                    "`{line}` sets bits above the word's {} bits",
                    self.width
                )));
            }
            if d != 0 {
                bits[bit / 64] |= d << (bit % 64);
            }
        }
        Ok(bits)
    }

    /// The raw value of field `i` in a parsed word (sign-extended if signed).
    pub fn raw(&self, bits: &[u64], i: usize) -> i64 {
        let f = &self.fields[i];
        let v = extract(bits, f.offset, f.width);
        if f.signed && f.width < 64 && v >> (f.width - 1) & 1 == 1 {
            (v | !0u64 << f.width) as i64
        } else {
            v as i64
        }
    }

    /// Decode a parsed word into a value: `list` lists the value's fields, which are replaced.
    pub fn decode(
        &self,
        bits: &[u64],
        list: impl FnOnce(&mut dyn Fields),
    ) -> Result<(), WordError> {
        let mut d = Decoder {
            layout: self,
            bits,
            next: 0,
        };
        list(&mut d);
        if d.next != self.fields.len() {
            return Err(WordError(format!(
                "{} fields listed, the layout has {}",
                d.next,
                self.fields.len()
            )));
        }
        Ok(())
    }

    /// A parsed word's fields as text: `name = raw (value)`.
    pub fn describe(&self, bits: &[u64]) -> Vec<String> {
        (0..self.fields.len())
            .map(|i| {
                let f = &self.fields[i];
                let raw = self.raw(bits, i);
                match f.kind {
                    "fixed" | "binary32" => format!("{} = {raw} ({})", f.name, f.value(raw)),
                    _ => format!("{} = {raw}", f.name),
                }
            })
            .collect()
    }
}

fn extract(bits: &[u64], offset: u32, width: u32) -> u64 {
    let (limb, shift) = ((offset / 64) as usize, offset % 64);
    let mut v = bits[limb] >> shift;
    if shift + width > 64 {
        v |= bits[limb + 1] << (64 - shift);
    }
    if width < 64 {
        v &= (1u64 << width) - 1;
    }
    v
}

fn write_hex(out: &mut String, bits: &[u64], digits: usize) {
    for i in (0..digits).rev() {
        let bit = i * 4;
        let d = (bits[bit / 64] >> (bit % 64)) & 0xf;
        // Writing to a String cannot fail.
        let _ = write!(out, "{d:x}");
    }
}

/// Builds a layout from a listing.
struct LayoutBuilder<'m> {
    model: &'m toml::Value,
    layout: Layout,
    error: Option<WordError>,
}

impl LayoutBuilder<'_> {
    fn format(&self, key: &str) -> Result<Format, WordError> {
        let mut v = self.model;
        for part in key.split('.') {
            v = v
                .get(part)
                .ok_or_else(|| WordError(format!("the model has no key `{key}`")))?;
        }
        v.clone()
            .try_into()
            .map_err(|e| WordError(format!("model key `{key}` is not a format: {e}")))
    }
}

impl Fields for LayoutBuilder<'_> {
    fn field(&mut self, name: fmt::Arguments<'_>, kind: FieldKind, _: &mut i64) {
        let (width, signed, frac_bits, key, kind) = match kind {
            FieldKind::Fixed { key } => match self.format(key) {
                Ok(f) => (
                    f.total_bits(),
                    f.signed,
                    Some(f.frac_bits),
                    Some(key.to_string()),
                    "fixed",
                ),
                Err(e) => {
                    self.error.get_or_insert(e);
                    return;
                }
            },
            FieldKind::Uint { bits } => (bits, false, None, None, "uint"),
            FieldKind::Flag => (1, false, None, None, "flag"),
            FieldKind::Binary32 => (32, false, None, None, "binary32"),
        };
        let l = &mut self.layout;
        l.fields.push(Field {
            name: name.to_string(),
            offset: l.width,
            width,
            signed,
            frac_bits,
            key,
            kind,
        });
        l.width += width;
    }
}

/// Packs a value's fields into a word.
struct Encoder<'l> {
    layout: &'l Layout,
    next: usize,
    bits: Vec<u64>,
    error: Option<WordError>,
}

impl Fields for Encoder<'_> {
    fn field(&mut self, name: fmt::Arguments<'_>, _: FieldKind, raw: &mut i64) {
        let Some(f) = self.layout.fields.get(self.next) else {
            self.error
                .get_or_insert_with(|| WordError(format!("field {name} is not in the layout")));
            return;
        };
        self.next += 1;
        if !f.holds(*raw) {
            self.error.get_or_insert_with(|| {
                WordError(format!(
                    "field {} = {} does not fit {} {} bits",
                    f.name,
                    raw,
                    if f.signed { "signed" } else { "unsigned" },
                    f.width
                ))
            });
            return;
        }
        let v = if f.width < 64 {
            (*raw as u64) & ((1u64 << f.width) - 1)
        } else {
            *raw as u64
        };
        let (limb, shift) = ((f.offset / 64) as usize, f.offset % 64);
        self.bits[limb] |= v << shift;
        if shift + f.width > 64 {
            self.bits[limb + 1] |= v >> (64 - shift);
        }
    }
}

/// Replaces a value's fields by a word's.
struct Decoder<'l> {
    layout: &'l Layout,
    bits: &'l [u64],
    next: usize,
}

impl Fields for Decoder<'_> {
    fn field(&mut self, _: fmt::Arguments<'_>, _: FieldKind, raw: &mut i64) {
        if self.next < self.layout.fields.len() {
            *raw = self.layout.raw(self.bits, self.next);
        }
        self.next += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn list(f: &mut dyn Fields, v: &mut (i64, i64, bool, u32, f32)) {
        f.num(format_args!("a"), "lod.lambda", &mut v.0);
        f.num(format_args!("b"), "interp.uv", &mut v.1);
        f.flag(format_args!("c"), &mut v.2);
        f.uint(format_args!("d"), 5, &mut v.3);
        f.binary32(format_args!("e"), &mut v.4);
    }

    #[test]
    fn a_word_round_trips_through_its_hex_and_fields_sit_at_their_offsets() {
        let model = crate::config::preset("d3d11").unwrap();
        let layout = Layout::of(&model, |f| list(f, &mut Default::default())).unwrap();
        let (lambda, uv) = (model.lod.lambda, model.interp.uv);
        assert_eq!(layout.fields[0].width, lambda.total_bits());
        assert_eq!(layout.fields[1].offset, lambda.total_bits());
        assert_eq!(
            layout.width,
            lambda.total_bits() + uv.total_bits() + 1 + 5 + 32
        );
        let mut v = (-3, lambda.max_raw().min(uv.max_raw()), true, 17, -1.5f32);
        let mut hex = String::new();
        layout.encode(&mut hex, |f| list(f, &mut v)).unwrap();
        assert_eq!(hex.len(), layout.digits());
        let bits = layout.parse(&hex).unwrap();
        // Two's complement: −3 at the lambda width.
        let w = lambda.total_bits();
        assert_eq!(extract(&bits, 0, w), (1u64 << w) - 3);
        let mut back = Default::default();
        layout.decode(&bits, |f| list(f, &mut back)).unwrap();
        assert_eq!(back, v);
    }

    #[test]
    fn words_that_do_not_fit_are_refused() {
        let model = crate::config::preset("d3d11").unwrap();
        let layout = Layout::of(&model, |f| list(f, &mut Default::default())).unwrap();
        let mut v = (0, 0, false, 32, 0.0f32);
        let err = layout.encode(&mut String::new(), |f| list(f, &mut v));
        assert!(err.unwrap_err().0.contains("field d = 32"));
        assert!(layout.parse("12").is_err());
        let too_high = format!("f{}", "0".repeat(layout.digits() - 1));
        if !layout.width.is_multiple_of(4) {
            assert!(layout.parse(&too_high).is_err());
        }
        let missing = Layout::of(&model, |f| f.num(format_args!("x"), "lod.nothing", &mut 0));
        assert!(missing.unwrap_err().0.contains("lod.nothing"));
    }
}
