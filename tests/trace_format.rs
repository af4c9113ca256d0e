//! The trace format: round trips, ordering, and refusal of every kind of damaged input.
//!
//! Traces are built here from synthetic headers and items (no scene recorder). Random tests are
//! seeded; the seed is printed so a failure can be replayed.

use std::io::Cursor;
use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use texsim::atomic::{write_atomic, write_atomic_bytes};
use texsim::scene::TextureSpec;
use texsim::trace::*;
use texsim_models::texture::WrapMode;

// ---------------------------------------------------------------------------------------------
// Synthetic traces.

/// SplitMix64: a tiny seeded generator for test data.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn f32(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

const W: u32 = 64;
const H: u32 = 48;

fn header(primitives: u64, quads: u64) -> TraceHeader {
    TraceHeader {
        scene_name: "synthetic checker".into(),
        width: W,
        height: H,
        order: FragmentOrder::Tiled,
        effects: Effects {
            color_texture: true,
            ..Effects::default()
        },
        background: [10, 20, 30, 255],
        textures: vec![TextureRef {
            name: "checker".into(),
            source: TextureSpec::Checker {
                size: [32, 32],
                squares: 4,
                colors: [[0, 0, 0, 255], [255, 255, 255, 255]],
            },
            width: 32,
            height: 32,
            format: Default::default(),
            color_space: Default::default(),
            content_hash: 0x0123_4567_89ab_cdef,
            flip_v: false,
        }],
        materials: vec![
            MaterialRef {
                name: "ground".into(),
                texture: 0,
                wrap_u: WrapMode::Repeat,
                wrap_v: WrapMode::Clamp,
                shading: None,
            },
            MaterialRef {
                name: "wall".into(),
                texture: 0,
                wrap_u: WrapMode::Mirror,
                wrap_v: WrapMode::Repeat,
                shading: None,
            },
        ],
        bump_maps: vec![],
        environment: None,
        primitive_count: primitives,
        quad_count: quads,
    }
}

fn random_primitive(rng: &mut Rng) -> Primitive {
    let mut p = Primitive {
        material: rng.below(2) as u16,
        ..Primitive::default()
    };
    for v in &mut p.vertices {
        v.clip = [
            rng.f32(-2.0, 2.0),
            rng.f32(-2.0, 2.0),
            rng.f32(0.0, 1.0),
            rng.f32(0.1, 10.0),
        ];
        v.uv = [rng.f32(-4.0, 4.0), rng.f32(-4.0, 4.0)];
    }
    p
}

fn random_quad(rng: &mut Rng, defined: u64) -> Quad {
    Quad {
        x: (rng.below((W / 2) as u64) * 2) as u16,
        y: (rng.below((H / 2) as u64) * 2) as u16,
        coverage: 1 + rng.below(15) as u8,
        primitive: rng.below(defined) as u32,
    }
}

/// A random interleaving: runs of primitives, each followed by a run of quads over the primitives
/// defined so far.
fn random_items(seed: u64, runs: usize, max_run: u64) -> Vec<TraceItem> {
    let mut rng = Rng(seed);
    let mut items = Vec::new();
    let mut defined = 0u64;
    for _ in 0..runs {
        for _ in 0..1 + rng.below(max_run) {
            items.push(TraceItem::Primitive(random_primitive(&mut rng)));
            defined += 1;
        }
        for _ in 0..1 + rng.below(max_run * 3) {
            items.push(TraceItem::Quad(random_quad(&mut rng, defined)));
        }
    }
    items
}

fn counts(items: &[TraceItem]) -> (u64, u64) {
    let p = items
        .iter()
        .filter(|i| matches!(i, TraceItem::Primitive(_)))
        .count() as u64;
    (p, items.len() as u64 - p)
}

fn write_items(items: &[TraceItem]) -> (TraceHeader, Vec<u8>) {
    let (p, q) = counts(items);
    let h = header(p, q);
    let mut w = TraceWriter::new(Vec::new(), &h).expect("valid header");
    for item in items {
        match item {
            TraceItem::Primitive(p) => w.primitive(p).expect("valid primitive"),
            TraceItem::Quad(q) => w.quad(q).expect("valid quad"),
        }
    }
    (h, w.finish().expect("counts match"))
}

/// A small trace: a few primitives and quads, interleaved, four item chunks.
fn small_trace() -> (TraceHeader, Vec<TraceItem>, Vec<u8>) {
    let mut rng = Rng(7);
    let mut items = Vec::new();
    items.push(TraceItem::Primitive(random_primitive(&mut rng)));
    for _ in 0..3 {
        items.push(TraceItem::Quad(random_quad(&mut rng, 1)));
    }
    items.push(TraceItem::Primitive(random_primitive(&mut rng)));
    items.push(TraceItem::Quad(random_quad(&mut rng, 2)));
    let (h, bytes) = write_items(&items);
    (h, items, bytes)
}

/// Read a whole trace through `next_item`.
fn read_items(bytes: &[u8]) -> Result<(TraceHeader, Vec<TraceItem>, u64), TraceError> {
    let mut r = TraceReader::new(Cursor::new(bytes))?;
    let mut items = Vec::new();
    while let Some(item) = r.next_item()? {
        items.push(item);
    }
    // After END the reader keeps saying None.
    assert!(r.next_item()?.is_none());
    assert!(r.next_chunk()?.is_none());
    Ok((r.header().clone(), items, r.offset()))
}

/// (tag, start offset, payload length) of every chunk of a well-formed trace.
fn chunk_layout(bytes: &[u8]) -> Vec<([u8; 4], usize, usize)> {
    let mut out = Vec::new();
    let mut at = PREAMBLE_SIZE;
    while at < bytes.len() {
        let tag: [u8; 4] = bytes[at..at + 4].try_into().unwrap();
        let len = u32::from_le_bytes(bytes[at + 4..at + 8].try_into().unwrap()) as usize;
        out.push((tag, at, len));
        at += CHUNK_HEADER_SIZE + len + CHUNK_CRC_SIZE;
    }
    assert_eq!(at, bytes.len());
    out
}

// Raw building blocks, for traces the writer refuses to produce.

fn prim_payload(ps: &[Primitive]) -> Vec<u8> {
    let mut v = Vec::new();
    for p in ps {
        encode_primitive(p, false, &mut v);
    }
    v
}

fn quad_payload(qs: &[Quad]) -> Vec<u8> {
    let mut v = Vec::new();
    for q in qs {
        encode_quad(q, &mut v);
    }
    v
}

/// Preamble, HEAD with `h` as JSON, then `chunks` as given (each with a correct CRC).
fn raw_trace(h: &TraceHeader, chunks: &[([u8; 4], u32, Vec<u8>)]) -> Vec<u8> {
    let mut out = preamble().to_vec();
    let mut crc = encode_chunk(TAG_HEAD, 1, &serde_json::to_vec(h).unwrap(), 0, &mut out);
    for (tag, count, payload) in chunks {
        crc = encode_chunk(*tag, *count, payload, crc, &mut out);
    }
    out
}

fn prim_chunk(ps: &[Primitive]) -> ([u8; 4], u32, Vec<u8>) {
    (TAG_PRIM, ps.len() as u32, prim_payload(ps))
}

fn quad_chunk(qs: &[Quad]) -> ([u8; 4], u32, Vec<u8>) {
    (TAG_QUAD, qs.len() as u32, quad_payload(qs))
}

fn end_chunk(p: u64, q: u64) -> ([u8; 4], u32, Vec<u8>) {
    (TAG_END, 1, end_payload(p, q).to_vec())
}

fn good_prim() -> Primitive {
    random_primitive(&mut Rng(99))
}

fn good_quad() -> Quad {
    Quad {
        x: 4,
        y: 6,
        coverage: 0b1011,
        primitive: 0,
    }
}

fn read_err(bytes: &[u8]) -> TraceError {
    match read_items(bytes) {
        Ok(_) => panic!("a bad trace was accepted"),
        Err(e) => e,
    }
}

// ---------------------------------------------------------------------------------------------
// Round trips and ordering.

#[test]
fn round_trip_preserves_header_and_every_item() {
    let seed = 0x5eed_0001;
    println!("seed {seed:#x}");
    let items = random_items(seed, 40, 200);
    let (h, bytes) = write_items(&items);
    let (h2, items2, offset) = read_items(&bytes).expect("own output reads back");
    assert_eq!(h2, h);
    assert_eq!(items2.len(), items.len());
    for (i, (a, b)) in items.iter().zip(&items2).enumerate() {
        // Bit-exact, including the float payloads.
        assert_eq!(a, b, "item {i}");
    }
    assert_eq!(offset, bytes.len() as u64, "offset() after END = file size");

    // The whole-file helper agrees.
    let (h3, ps, qs) = read_all(Cursor::new(&bytes)).unwrap();
    assert_eq!(h3, h);
    assert_eq!(ps.len() + qs.len(), items.len());

    // Writing the decoded items again gives the same bytes (the encoding is canonical).
    let (_, again) = write_items(&items2);
    assert_eq!(again, bytes);
}

#[test]
fn round_trip_preserves_float_bit_patterns() {
    let mut p = good_prim();
    p.vertices[0].clip = [-0.0, f32::MIN_POSITIVE / 2.0, f32::MAX, f32::MIN_POSITIVE];
    p.vertices[1].uv = [f32::MIN, 1e-45];
    let items = vec![TraceItem::Primitive(p), TraceItem::Quad(good_quad())];
    let (_, bytes) = write_items(&items);
    let (_, back, _) = read_items(&bytes).unwrap();
    let TraceItem::Primitive(q) = back[0] else {
        panic!("expected a primitive")
    };
    for (a, b) in p.vertices.iter().zip(&q.vertices) {
        for (x, y) in a.clip.iter().chain(&a.uv).zip(b.clip.iter().chain(&b.uv)) {
            assert_eq!(x.to_bits(), y.to_bits());
        }
    }
}

#[test]
fn empty_trace_round_trips() {
    let (h, bytes) = write_items(&[]);
    let (h2, items, _) = read_items(&bytes).unwrap();
    assert_eq!(h2, h);
    assert!(items.is_empty());
    // preamble + HEAD + END only
    let tags: Vec<_> = chunk_layout(&bytes).iter().map(|c| c.0).collect();
    assert_eq!(tags, vec![TAG_HEAD, TAG_END]);
}

#[test]
fn chunks_follow_item_order_when_kinds_interleave() {
    let seed = 0x5eed_0002;
    println!("seed {seed:#x}");
    // Long runs exceed CHUNK_ITEMS, so runs are split into several chunks as well.
    let mut items = random_items(seed, 12, 50);
    let mut rng = Rng(seed ^ 1);
    items.push(TraceItem::Primitive(random_primitive(&mut rng)));
    let defined = counts(&items).0;
    for _ in 0..CHUNK_ITEMS * 2 + 17 {
        items.push(TraceItem::Quad(random_quad(&mut rng, defined)));
    }
    let (_, bytes) = write_items(&items);

    // Expected chunk sequence: each maximal run of one kind, split every CHUNK_ITEMS items.
    let mut expected: Vec<([u8; 4], usize)> = Vec::new();
    let mut run: Option<([u8; 4], usize)> = None;
    for item in &items {
        let tag = if matches!(item, TraceItem::Primitive(_)) {
            TAG_PRIM
        } else {
            TAG_QUAD
        };
        match &mut run {
            Some((t, n)) if *t == tag && *n < CHUNK_ITEMS => *n += 1,
            _ => {
                if let Some(r) = run.take() {
                    expected.push(r);
                }
                run = Some((tag, 1));
            }
        }
    }
    expected.extend(run);

    let mut r = TraceReader::new(Cursor::new(&bytes)).unwrap();
    let mut got = Vec::new();
    let mut defined = 0u64;
    while let Some(chunk) = r.next_chunk().unwrap() {
        match chunk {
            TraceChunk::Primitives(p) => {
                defined += p.len() as u64;
                got.push((TAG_PRIM, p.len()));
            }
            TraceChunk::Quads(q) => {
                assert!(
                    q.iter().all(|q| (q.primitive as u64) < defined),
                    "quad before its primitive"
                );
                got.push((TAG_QUAD, q.len()));
            }
        }
    }
    assert_eq!(got, expected);

    // The bytes say the same: HEAD, the item chunks in that order, END.
    let layout = chunk_layout(&bytes);
    assert_eq!(layout.first().unwrap().0, TAG_HEAD);
    assert_eq!(layout.last().unwrap().0, TAG_END);
    let tags: Vec<_> = layout[1..layout.len() - 1].iter().map(|c| c.0).collect();
    assert_eq!(tags, expected.iter().map(|e| e.0).collect::<Vec<_>>());
}

#[test]
fn next_item_and_next_chunk_can_be_mixed() {
    let items = random_items(0x5eed_0003, 5, 20);
    let (_, bytes) = write_items(&items);
    let mut r = TraceReader::new(Cursor::new(&bytes)).unwrap();
    let mut back = Vec::new();
    let mut turn = 0;
    loop {
        turn += 1;
        if turn % 2 == 0 {
            match r.next_chunk().unwrap() {
                Some(TraceChunk::Primitives(p)) => {
                    back.extend(p.iter().map(|p| TraceItem::Primitive(*p)))
                }
                Some(TraceChunk::Quads(q)) => back.extend(q.iter().map(|q| TraceItem::Quad(*q))),
                None => break,
            }
        } else {
            match r.next_item().unwrap() {
                Some(item) => back.push(item),
                None => break,
            }
        }
    }
    assert_eq!(back, items);
}

// ---------------------------------------------------------------------------------------------
// Damaged input.

#[test]
fn truncation_at_every_offset_is_refused_as_truncated() {
    let (_, _, bytes) = small_trace();
    assert!(read_items(&bytes).is_ok());
    for cut in 0..bytes.len() {
        match read_items(&bytes[..cut]) {
            Ok(_) => panic!("trace cut to {cut} of {} bytes was accepted", bytes.len()),
            Err(TraceError::Truncated { end, .. }) => {
                assert_eq!(end, cut as u64, "truncation reported at the wrong offset")
            }
            Err(e) => panic!("cut at {cut}: expected Truncated, got {e:?}"),
        }
    }
    // Message says where and inside what.
    let e = read_err(&bytes[..bytes.len() - 2]);
    let msg = e.to_string();
    println!("{msg}");
    assert!(
        msg.contains(&format!("byte offset {}", bytes.len() - 2)),
        "{msg}"
    );
    assert!(msg.contains("checksum of chunk"), "{msg}");
    let e = read_err(&bytes[..PREAMBLE_SIZE + 20]);
    assert!(
        e.to_string().contains("payload of chunk 0 (tag \"HEAD\")"),
        "{e}"
    );
}

#[test]
fn every_single_bit_flip_is_refused() {
    let (_, _, bytes) = small_trace();
    let layout = chunk_layout(&bytes);
    // Byte ranges of the chunk length fields: a flip there changes how much is read.
    let length_field = |at: usize| layout.iter().any(|&(_, s, _)| at >= s + 4 && at < s + 8);
    let mut kinds = std::collections::BTreeMap::<&str, usize>::new();
    for byte in 0..bytes.len() {
        for bit in 0..8 {
            let mut b = bytes.clone();
            b[byte] ^= 1 << bit;
            let e = match read_items(&b) {
                Ok(_) => panic!("flip of bit {bit} of byte {byte} was accepted"),
                Err(e) => e,
            };
            let kind = match (&e, byte) {
                (TraceError::BadMagic { .. }, 0..=7) => "magic",
                (TraceError::UnsupportedVersion { .. }, 8..=11) => "version",
                (TraceError::ChecksumMismatch { .. }, 12..) => "checksum",
                (TraceError::Truncated { .. } | TraceError::ChunkTooLarge { .. }, _)
                    if length_field(byte) =>
                {
                    "length"
                }
                _ => panic!("flip of bit {bit} of byte {byte}: unexpected error {e:?}"),
            };
            *kinds.entry(kind).or_default() += 1;
        }
    }
    println!("bit flips refused by kind: {kinds:?}");
    assert_eq!(kinds.values().sum::<usize>(), bytes.len() * 8);
}

#[test]
fn checksum_error_names_chunk_tag_and_offset() {
    let (_, _, bytes) = small_trace();
    let layout = chunk_layout(&bytes);
    let (tag, start, _) = layout[2];
    assert_eq!(tag, TAG_QUAD);
    let mut b = bytes.clone();
    b[start + CHUNK_HEADER_SIZE + 3] ^= 0x10;
    let e = read_err(&b);
    assert!(
        matches!(e, TraceError::ChecksumMismatch { chunk: 2, offset, .. } if offset == start as u64),
        "{e:?}"
    );
    let msg = e.to_string();
    println!("{msg}");
    assert!(
        msg.contains("chunk 2") && msg.contains("\"QUAD\"") && msg.contains(&start.to_string()),
        "{msg}"
    );
}

#[derive(Clone, Debug)]
enum Edit {
    Overwrite { at: usize, bytes: Vec<u8> },
    Insert { at: usize, bytes: Vec<u8> },
    Delete { at: usize, len: usize },
}

fn apply(bytes: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for e in edits {
        let n = b.len();
        match e {
            Edit::Overwrite { at, bytes } => {
                for (i, v) in bytes.iter().enumerate() {
                    if let Some(x) = b.get_mut(at % (n + 1) + i) {
                        *x ^= v | 1; // always changes the byte
                    }
                }
            }
            Edit::Insert { at, bytes } => {
                let at = at % (n + 1);
                b.splice(at..at, bytes.iter().copied());
            }
            Edit::Delete { at, len } => {
                let at = at % (n + 1);
                let end = (at + len).min(n);
                b.drain(at..end);
            }
        }
    }
    b
}

fn edit_strategy() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(at, bytes)| Edit::Overwrite { at, bytes }),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..24))
            .prop_map(|(at, bytes)| Edit::Insert { at, bytes }),
        (any::<usize>(), 1usize..40).prop_map(|(at, len)| Edit::Delete { at, len }),
    ]
}

fn seeded_runner(seed: [u8; 32], cases: u32) -> TestRunner {
    println!(
        "proptest seed {}",
        seed.iter().map(|b| format!("{b:02x}")).collect::<String>()
    );
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &seed))
}

#[test]
fn random_edits_never_panic_and_never_pass_as_different_content() {
    let (h, items, bytes) = small_trace();
    let mut runner = seeded_runner(*b"texsim trace_format edits seed 1", 3000);
    runner
        .run(&prop::collection::vec(edit_strategy(), 1..4), |edits| {
            let damaged = apply(&bytes, &edits);
            match read_items(&damaged) {
                Err(_) => Ok(()),
                Ok((h2, items2, _)) => {
                    // Accepted: only allowed if it is exactly the original content.
                    prop_assert_eq!(&h2, &h);
                    prop_assert_eq!(&items2, &items);
                    Ok(())
                }
            }
        })
        .unwrap();
}

/// Rewrites every chunk's CRC so corruption reaches the semantic checks behind the checksum.
fn fix_checksums(bytes: &mut [u8]) -> bool {
    texsim::trace::reseal_checksums(bytes)
}

#[test]
fn random_payload_edits_behind_valid_checksums_never_panic() {
    let (_, items, bytes) = small_trace();
    let mut runner = seeded_runner(*b"texsim trace_format crcfix seed2", 3000);
    let payload_edit = (
        PREAMBLE_SIZE..bytes.len(),
        prop::collection::vec(any::<u8>(), 1..6),
    );
    runner
        .run(&prop::collection::vec(payload_edit, 1..3), |edits| {
            let mut b = bytes.clone();
            for (at, v) in &edits {
                for (i, x) in v.iter().enumerate() {
                    if let Some(y) = b.get_mut(at + i) {
                        *y ^= x | 1;
                    }
                }
            }
            fix_checksums(&mut b);
            match read_items(&b) {
                Err(e) => {
                    // Every error renders a message.
                    prop_assert!(!e.to_string().is_empty());
                }
                Ok((h2, items2, _)) => {
                    // Accepted content must satisfy every rule the reader promises.
                    prop_assert!(validate_header(&h2).is_ok());
                    let mut defined = 0u64;
                    for item in &items2 {
                        match item {
                            TraceItem::Primitive(p) => {
                                prop_assert!(check_primitive(p, h2.materials.len()).is_ok());
                                defined += 1;
                            }
                            TraceItem::Quad(q) => {
                                prop_assert!(check_quad(q, h2.width, h2.height, defined).is_ok())
                            }
                        }
                    }
                    let (p, q) = counts(&items2);
                    prop_assert_eq!((p, q), (h2.primitive_count, h2.quad_count));
                    let _ = &items;
                }
            }
            Ok::<(), TestCaseError>(())
        })
        .unwrap();
}

#[test]
fn wrong_magic_names_the_found_value() {
    let (_, _, mut bytes) = small_trace();
    bytes[..8].copy_from_slice(b"PK\x03\x04zip!");
    let e = read_err(&bytes);
    assert!(matches!(e, TraceError::BadMagic { found } if &found == b"PK\x03\x04zip!"));
    let msg = e.to_string();
    assert!(msg.contains("PK\\x03\\x04zip!"), "{msg}");
    assert!(msg.contains("50 4b 03 04"), "{msg}");
    assert!(msg.contains("TEXSIMTR"), "{msg}");
}

#[test]
fn wrong_version_names_found_and_supported() {
    let (_, _, mut bytes) = small_trace();
    bytes[8..12].copy_from_slice(&7u32.to_le_bytes());
    let e = read_err(&bytes);
    assert!(matches!(
        e,
        TraceError::UnsupportedVersion {
            found: 7,
            supported: VERSION
        }
    ));
    let msg = e.to_string();
    assert!(msg.contains("version 7"), "{msg}");
    assert!(msg.contains(&format!("version {VERSION}")), "{msg}");
}

#[test]
fn quad_with_undefined_primitive_is_refused_despite_valid_checksum() {
    let h = header(1, 2);
    let q_bad = Quad {
        primitive: 1,
        ..good_quad()
    };
    let bytes = raw_trace(
        &h,
        &[
            prim_chunk(&[good_prim()]),
            quad_chunk(&[good_quad(), q_bad]),
            end_chunk(1, 2),
        ],
    );
    let layout = chunk_layout(&bytes);
    let quad_chunk_start = layout[2].1 as u64;
    let e = read_err(&bytes);
    match &e {
        TraceError::InvalidQuad {
            at,
            problem:
                QuadProblem::UndefinedPrimitive {
                    primitive: 1,
                    defined: 1,
                },
        } => {
            assert_eq!((at.chunk, at.index, at.in_chunk), (2, 1, 1));
            assert_eq!(
                at.offset,
                quad_chunk_start + CHUNK_HEADER_SIZE as u64 + QUAD_RECORD_SIZE as u64
            );
        }
        other => panic!("expected UndefinedPrimitive, got {other:?}"),
    }
    let msg = e.to_string();
    assert!(
        msg.contains("quad 1") && msg.contains("chunk 2") && msg.contains("primitive 1"),
        "{msg}"
    );

    // A quad before any primitive at all.
    let bytes = raw_trace(&header(1, 1), &[quad_chunk(&[good_quad()])]);
    assert!(matches!(
        read_err(&bytes),
        TraceError::InvalidQuad {
            problem: QuadProblem::UndefinedPrimitive { defined: 0, .. },
            ..
        }
    ));

    // The writer refuses to produce it.
    let mut w = TraceWriter::new(Vec::new(), &header(1, 1)).unwrap();
    let e = w.quad(&good_quad()).unwrap_err();
    assert!(matches!(
        e,
        TraceError::InvalidQuad {
            problem: QuadProblem::UndefinedPrimitive { .. },
            ..
        }
    ));
}

/// Each case: a raw trace and a predicate on the error it must produce.
#[test]
fn every_validation_rule_has_its_own_error() {
    type Check = fn(&TraceError) -> bool;
    let p = good_prim();
    let q = good_quad();
    let h = header(1, 1);
    let ok_chunks = || vec![prim_chunk(&[p]), quad_chunk(&[q]), end_chunk(1, 1)];
    let with_header = |f: &dyn Fn(&mut TraceHeader)| {
        let mut h = header(1, 1);
        f(&mut h);
        raw_trace(&h, &ok_chunks())
    };
    let with_quad = |f: &dyn Fn(&mut Quad)| {
        let mut q = q;
        f(&mut q);
        raw_trace(&h, &[prim_chunk(&[p]), quad_chunk(&[q]), end_chunk(1, 1)])
    };
    let with_prim = |f: &dyn Fn(&mut Primitive)| {
        let mut p = p;
        f(&mut p);
        raw_trace(&h, &[prim_chunk(&[p]), quad_chunk(&[q]), end_chunk(1, 1)])
    };
    let mut after_end = raw_trace(&h, &ok_chunks());
    after_end.push(0);
    let mut head_json_big = preamble().to_vec();
    head_json_big.extend_from_slice(b"HEAD");
    head_json_big.extend_from_slice(&(MAX_HEADER_JSON + 1).to_le_bytes());
    head_json_big.extend_from_slice(&1u32.to_le_bytes());
    let mut huge_payload = raw_trace(&h, &[]);
    huge_payload.extend_from_slice(b"QUAD");
    huge_payload.extend_from_slice(&u32::MAX.to_le_bytes());
    huge_payload.extend_from_slice(&(u32::MAX / 9).to_le_bytes());
    let mut missing_head = preamble().to_vec();
    encode_chunk(TAG_PRIM, 1, &prim_payload(&[p]), 0, &mut missing_head);
    let mut bad_json = preamble().to_vec();
    encode_chunk(TAG_HEAD, 1, b"{\"scene_name\": 3}", 0, &mut bad_json);

    let cases: Vec<(&str, Vec<u8>, Check)> = vec![
        ("valid", raw_trace(&h, &ok_chunks()), |_| false),
        (
            "unknown tag",
            raw_trace(&h, &[(*b"TEXL", 1, vec![1, 2, 3])]),
            |e| matches!(e, TraceError::UnknownTag { chunk: 1, tag: Tag(t), .. } if t == b"TEXL"),
        ),
        (
            "length not a multiple",
            raw_trace(&h, &[(TAG_QUAD, 1, vec![0; 10])]),
            |e| {
                matches!(
                    e,
                    TraceError::BadChunkLength {
                        length: 10,
                        count: 1,
                        record_size: 9,
                        ..
                    }
                )
            },
        ),
        (
            "length ≠ count × size",
            raw_trace(&h, &[(TAG_QUAD, 3, quad_payload(&[q, q]))]),
            |e| {
                matches!(
                    e,
                    TraceError::BadChunkLength {
                        length: 18,
                        count: 3,
                        ..
                    }
                )
            },
        ),
        (
            "empty item chunk",
            raw_trace(&h, &[(TAG_PRIM, 0, vec![])]),
            |e| matches!(e, TraceError::BadChunkCount { count: 0, .. }),
        ),
        ("payload > 16 MiB", huge_payload, |e| {
            matches!(
                e,
                TraceError::ChunkTooLarge {
                    limit: MAX_PAYLOAD,
                    length: u32::MAX,
                    ..
                }
            )
        }),
        ("header JSON > 1 MiB", head_json_big, |e| {
            matches!(
                e,
                TraceError::ChunkTooLarge {
                    chunk: 0,
                    limit: MAX_HEADER_JSON,
                    ..
                }
            )
        }),
        ("first chunk not HEAD", missing_head, |e| {
            matches!(e, TraceError::MissingHeader { .. })
        }),
        ("header JSON invalid", bad_json, |e| {
            matches!(e, TraceError::HeaderJson { offset: 24, .. })
        }),
        ("width 0", with_header(&|h| h.width = 0), |e| {
            matches!(
                e,
                TraceError::InvalidHeader {
                    problem: HeaderProblem::Resolution { width: 0, .. },
                    ..
                }
            )
        }),
        ("height > 16384", with_header(&|h| h.height = 16385), |e| {
            matches!(
                e,
                TraceError::InvalidHeader {
                    problem: HeaderProblem::Resolution { .. },
                    ..
                }
            )
        }),
        (
            "texture index out of range",
            with_header(&|h| h.materials[1].texture = 1),
            |e| {
                matches!(
                    e,
                    TraceError::InvalidHeader {
                        problem: HeaderProblem::MaterialTexture {
                            material: 1,
                            texture: 1,
                            textures: 1,
                            ..
                        },
                        ..
                    }
                )
            },
        ),
        (
            "texture size 0",
            with_header(&|h| h.textures[0].width = 0),
            |e| {
                matches!(
                    e,
                    TraceError::InvalidHeader {
                        problem: HeaderProblem::TextureSize { .. },
                        ..
                    }
                )
            },
        ),
        ("odd x", with_quad(&|q| q.x = 5), |e| {
            matches!(
                e,
                TraceError::InvalidQuad {
                    problem: QuadProblem::OddPosition { x: 5, .. },
                    ..
                }
            )
        }),
        ("odd y", with_quad(&|q| q.y = 1), |e| {
            matches!(
                e,
                TraceError::InvalidQuad {
                    problem: QuadProblem::OddPosition { y: 1, .. },
                    ..
                }
            )
        }),
        ("quad outside", with_quad(&|q| q.x = W as u16), |e| {
            matches!(
                e,
                TraceError::InvalidQuad {
                    problem: QuadProblem::OutsideResolution { .. },
                    ..
                }
            )
        }),
        ("quad far outside", with_quad(&|q| q.y = 65534), |e| {
            matches!(
                e,
                TraceError::InvalidQuad {
                    problem: QuadProblem::OutsideResolution { .. },
                    ..
                }
            )
        }),
        ("coverage 0", with_quad(&|q| q.coverage = 0), |e| {
            matches!(
                e,
                TraceError::InvalidQuad {
                    problem: QuadProblem::Coverage { coverage: 0 },
                    ..
                }
            )
        }),
        ("coverage 16", with_quad(&|q| q.coverage = 16), |e| {
            matches!(
                e,
                TraceError::InvalidQuad {
                    problem: QuadProblem::Coverage { coverage: 16 },
                    ..
                }
            )
        }),
        (
            "material out of range",
            with_prim(&|p| p.material = 2),
            |e| {
                matches!(
                    e,
                    TraceError::InvalidPrimitive {
                        at: ItemLocation {
                            chunk: 1,
                            index: 0,
                            ..
                        },
                        problem: PrimitiveProblem::MaterialOutOfRange {
                            material: 2,
                            materials: 2
                        },
                    }
                )
            },
        ),
        (
            "NaN uv",
            with_prim(&|p| p.vertices[2].uv[1] = f32::NAN),
            |e| {
                matches!(
                    e,
                    TraceError::InvalidPrimitive {
                        problem: PrimitiveProblem::NonFinite {
                            vertex: 2,
                            component: "v",
                            ..
                        },
                        ..
                    }
                )
            },
        ),
        (
            "infinite clip",
            with_prim(&|p| p.vertices[0].clip[0] = f32::INFINITY),
            |e| {
                matches!(
                    e,
                    TraceError::InvalidPrimitive {
                        problem: PrimitiveProblem::NonFinite { vertex: 0, .. },
                        ..
                    }
                )
            },
        ),
        ("w = 0", with_prim(&|p| p.vertices[1].clip[3] = 0.0), |e| {
            matches!(
                e,
                TraceError::InvalidPrimitive {
                    problem: PrimitiveProblem::NonPositiveW { vertex: 1, .. },
                    ..
                }
            )
        }),
        ("w < 0", with_prim(&|p| p.vertices[1].clip[3] = -1.0), |e| {
            matches!(
                e,
                TraceError::InvalidPrimitive {
                    problem: PrimitiveProblem::NonPositiveW { .. },
                    ..
                }
            )
        }),
        (
            "END ≠ header",
            raw_trace(
                &header(1, 2),
                &[prim_chunk(&[p]), quad_chunk(&[q, q]), end_chunk(1, 1)],
            ),
            |e| {
                matches!(
                    e,
                    TraceError::EndMismatch {
                        kind: ItemKind::Quad,
                        end: 1,
                        header: 2,
                        read: 2,
                        ..
                    }
                )
            },
        ),
        (
            "END = header but items missing",
            raw_trace(
                &header(1, 2),
                &[prim_chunk(&[p]), quad_chunk(&[q]), end_chunk(1, 2)],
            ),
            |e| {
                matches!(
                    e,
                    TraceError::EndMismatch {
                        kind: ItemKind::Quad,
                        end: 2,
                        header: 2,
                        read: 1,
                        ..
                    }
                )
            },
        ),
        (
            "more items than the header says",
            raw_trace(&header(1, 1), &[prim_chunk(&[p]), quad_chunk(&[q, q])]),
            |e| {
                matches!(
                    e,
                    TraceError::TooManyItems {
                        kind: ItemKind::Quad,
                        header: 1,
                        ..
                    }
                )
            },
        ),
        (
            "END with bad length",
            raw_trace(
                &h,
                &[prim_chunk(&[p]), quad_chunk(&[q]), (TAG_END, 1, vec![0; 8])],
            ),
            |e| {
                matches!(
                    e,
                    TraceError::BadChunkLength {
                        length: 8,
                        record_size: 16,
                        ..
                    }
                )
            },
        ),
        ("data after END", after_end, |e| {
            matches!(e, TraceError::DataAfterEnd { .. })
        }),
        (
            "second HEAD",
            raw_trace(
                &h,
                &[
                    prim_chunk(&[p]),
                    (TAG_HEAD, 1, serde_json::to_vec(&h).unwrap()),
                ],
            ),
            |e| matches!(e, TraceError::DuplicateHeader { chunk: 2, .. }),
        ),
        (
            "no END",
            raw_trace(&h, &[prim_chunk(&[p]), quad_chunk(&[q])]),
            |e| matches!(e, TraceError::Truncated { got: 0, .. }),
        ),
    ];
    for (name, bytes, check) in cases {
        match read_items(&bytes) {
            Ok(_) => assert_eq!(name, "valid", "case {name:?} was accepted"),
            Err(e) => {
                assert!(check(&e), "case {name:?}: unexpected error {e:?}");
                let msg = e.to_string();
                assert!(
                    msg.contains("offset") || msg.contains("magic") || msg.contains("version"),
                    "case {name:?}: message says no place: {msg}"
                );
                println!("{name}: {msg}");
            }
        }
    }
}

#[test]
fn too_many_materials_is_refused() {
    // 65536 materials do not fit in the 1 MiB header JSON, so the reader refuses them by size; the
    // semantic rule is checked by the writer and by `validate_header` directly.
    let mut h = header(0, 0);
    h.materials = vec![h.materials[0].clone(); MAX_MATERIALS + 1];
    assert_eq!(
        validate_header(&h),
        Err(HeaderProblem::TooManyMaterials { count: 65536 })
    );
    let e = TraceWriter::new(Vec::new(), &h).unwrap_err();
    assert!(matches!(
        e,
        TraceError::InvalidHeader {
            problem: HeaderProblem::TooManyMaterials { count: 65536 },
            ..
        }
    ));
    assert!(e.to_string().contains("65536 materials"), "{e}");
    let mut bytes = preamble().to_vec();
    encode_chunk(TAG_HEAD, 1, &serde_json::to_vec(&h).unwrap(), 0, &mut bytes);
    assert!(matches!(
        read_err(&bytes),
        TraceError::ChunkTooLarge { chunk: 0, .. }
    ));
    // The largest allowed count is accepted.
    h.materials.truncate(MAX_MATERIALS);
    assert!(validate_header(&h).is_ok());
}

#[test]
fn covered_pixels_must_be_on_screen() {
    // An odd width: the last quad column has its right pixels off screen; they may be helpers only.
    let mut h = header(1, 2);
    h.width = 63;
    let right_edge = Quad {
        x: 62,
        y: 0,
        coverage: 0b0101,
        primitive: 0,
    };
    let bytes = raw_trace(
        &h,
        &[
            prim_chunk(&[good_prim()]),
            quad_chunk(&[right_edge]),
            end_chunk(1, 1),
        ],
    );
    let h1 = TraceHeader {
        quad_count: 1,
        ..h.clone()
    };
    let ok = raw_trace(
        &h1,
        &[
            prim_chunk(&[good_prim()]),
            quad_chunk(&[right_edge]),
            end_chunk(1, 1),
        ],
    );
    assert!(read_items(&ok).is_ok());
    assert!(matches!(read_err(&bytes), TraceError::EndMismatch { .. }));
    let off = Quad {
        coverage: 0b0010,
        ..right_edge
    };
    let bad = raw_trace(
        &h1,
        &[
            prim_chunk(&[good_prim()]),
            quad_chunk(&[off]),
            end_chunk(1, 1),
        ],
    );
    assert!(matches!(
        read_err(&bad),
        TraceError::InvalidQuad {
            problem: QuadProblem::CoveredPixelOutside { x: 63, y: 0, .. },
            ..
        }
    ));
}

#[test]
fn reader_refuses_to_continue_after_an_error() {
    let h = header(1, 1);
    let mut bad = good_prim();
    bad.material = 9;
    let bytes = raw_trace(
        &h,
        &[
            prim_chunk(&[bad]),
            quad_chunk(&[good_quad()]),
            end_chunk(1, 1),
        ],
    );
    let mut r = TraceReader::new(Cursor::new(&bytes)).unwrap();
    assert!(matches!(
        r.next_chunk(),
        Err(TraceError::InvalidPrimitive { .. })
    ));
    assert!(matches!(r.next_chunk(), Err(TraceError::Failed { .. })));
    assert!(matches!(r.next_item(), Err(TraceError::Failed { .. })));
}

// ---------------------------------------------------------------------------------------------
// Writer rules.

#[test]
fn writer_refuses_invalid_items_and_wrong_totals() {
    let mut bad_header = header(0, 0);
    bad_header.width = 0;
    assert!(matches!(
        TraceWriter::new(Vec::new(), &bad_header),
        Err(TraceError::InvalidHeader { .. })
    ));

    let mut w = TraceWriter::new(Vec::new(), &header(1, 1)).unwrap();
    let mut p = good_prim();
    p.vertices[0].clip[3] = -0.5;
    assert!(matches!(
        w.primitive(&p),
        Err(TraceError::InvalidPrimitive { .. })
    ));
    w.primitive(&good_prim()).unwrap();
    // The refused primitive was not counted: the header's one primitive is now used up.
    assert!(matches!(
        w.primitive(&good_prim()),
        Err(TraceError::TooManyItems { .. })
    ));
    let e = w
        .quad(&Quad {
            coverage: 0,
            ..good_quad()
        })
        .unwrap_err();
    assert!(matches!(
        e,
        TraceError::InvalidQuad {
            problem: QuadProblem::Coverage { .. },
            ..
        }
    ));
    // Missing quad: finish refuses.
    assert!(matches!(
        w.finish(),
        Err(TraceError::CountMismatch {
            kind: ItemKind::Quad,
            header: 1,
            written: 0
        })
    ));

    // Writer-reported locations are where the record would be in the file.
    let mut w = TraceWriter::new(Vec::new(), &header(2, 1)).unwrap();
    w.primitive(&good_prim()).unwrap();
    let e = w
        .quad(&Quad {
            x: 3,
            ..good_quad()
        })
        .unwrap_err();
    let TraceError::InvalidQuad { at, .. } = e else {
        panic!("{e:?}")
    };
    assert_eq!(at.chunk, 2);
    let head_end = {
        let mut v = preamble().to_vec();
        encode_chunk(
            TAG_HEAD,
            1,
            &serde_json::to_vec(&header(2, 1)).unwrap(),
            0,
            &mut v,
        );
        v.len()
    };
    let quad_chunk_start = head_end + CHUNK_HEADER_SIZE + PRIMITIVE_RECORD_SIZE + CHUNK_CRC_SIZE;
    assert_eq!(at.offset, (quad_chunk_start + CHUNK_HEADER_SIZE) as u64);
}

#[test]
fn writer_reports_output_errors() {
    struct Broken(usize);
    impl std::io::Write for Broken {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            if self.0 < b.len() {
                return Err(std::io::Error::other("disk full"));
            }
            self.0 -= b.len();
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    assert!(matches!(
        TraceWriter::new(Broken(5), &header(0, 0)),
        Err(TraceError::Write(_))
    ));
    let mut w = TraceWriter::new(Broken(2000), &header(CHUNK_ITEMS as u64 * 2, 0)).unwrap();
    let mut failed = None;
    for i in 0..CHUNK_ITEMS * 2 {
        if let Err(e) = w.primitive(&good_prim()) {
            failed = Some((i, e));
            break;
        }
    }
    let (i, e) = failed.expect("the chunk write must fail");
    assert_eq!(i, CHUNK_ITEMS - 1, "the chunk is written when full");
    assert!(matches!(e, TraceError::Write(_)));
    assert!(matches!(
        w.primitive(&good_prim()),
        Err(TraceError::Failed { .. })
    ));
}

// ---------------------------------------------------------------------------------------------
// Summary and dump.

#[test]
fn summary_counts_and_prints() {
    let seed = 0x5eed_0004;
    println!("seed {seed:#x}");
    let items = random_items(seed, 10, 30);
    let (h, bytes) = write_items(&items);
    let s = summarize(TraceReader::new(Cursor::new(&bytes)).unwrap()).unwrap();
    let mut materials = Vec::new();
    let (mut covered, mut quads, mut per_material) = (0u64, 0u64, [0u64; 2]);
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for item in &items {
        match item {
            TraceItem::Primitive(p) => materials.push(p.material),
            TraceItem::Quad(q) => {
                quads += 1;
                covered += q.coverage.count_ones() as u64;
                per_material[materials[q.primitive as usize] as usize] += 1;
                x0 = x0.min(q.x as u32);
                y0 = y0.min(q.y as u32);
                x1 = x1.max(q.x as u32 + 2);
                y1 = y1.max(q.y as u32 + 2);
            }
        }
    }
    assert_eq!(s.header, h);
    assert_eq!(s.primitives, materials.len() as u64);
    assert_eq!(s.quads, quads);
    assert_eq!(s.covered_fragments, covered);
    assert_eq!(s.helper_pixels, quads * 4 - covered);
    assert_eq!(s.quads_per_material, per_material.to_vec());
    assert_eq!(s.bbox, Some([x0, y0, x1, y1]));
    assert_eq!(s.file_bytes, bytes.len() as u64);
    assert_eq!(s.chunks, chunk_layout(&bytes).len() as u64);
    let text = s.to_string();
    println!("{text}");
    for needle in [
        "synthetic checker",
        "64×48",
        "tiled",
        "color-texture",
        "0x0123456789abcdef",
        "\"ground\"",
        "mirror/repeat",
        &format!("quads:        {quads}"),
        &format!("{} bytes", bytes.len()),
    ] {
        assert!(text.contains(needle), "summary lacks {needle:?}");
    }

    // Summarizing a damaged trace fails like reading it does.
    let mut b = bytes.clone();
    let last = b.len() - 20;
    b[last] ^= 1;
    assert!(summarize(TraceReader::new(Cursor::new(&b)).unwrap()).is_err());
}

#[test]
fn dump_prints_one_line_per_item_and_verifies_the_rest() {
    let (_, items, bytes) = small_trace();
    let mut out = Vec::new();
    dump(
        TraceReader::new(Cursor::new(&bytes)).unwrap(),
        &mut out,
        100,
    )
    .unwrap();
    let text = String::from_utf8(out).unwrap();
    println!("{text}");
    let lines = text
        .lines()
        .filter(|l| l.starts_with("  prim ") || l.starts_with("  quad "))
        .count();
    assert_eq!(lines, items.len());
    assert!(text.contains("chunk 1 PRIM at byte offset"));

    let mut out = Vec::new();
    dump(TraceReader::new(Cursor::new(&bytes)).unwrap(), &mut out, 2).unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(
        text.contains(&format!("... {} more items not shown", items.len() - 2)),
        "{text}"
    );

    // Damage after the shown items is still found.
    let mut b = bytes.clone();
    let n = b.len();
    b[n - 1] ^= 1;
    let mut out = Vec::new();
    assert!(dump(TraceReader::new(Cursor::new(&b)).unwrap(), &mut out, 2).is_err());
}

// ---------------------------------------------------------------------------------------------
// Files.

fn dir_entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn write_atomic_leaves_nothing_on_error_and_replaces_on_success() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out").join("trace.bin");

    // Error before anything exists: no file, no temporary.
    let r = write_atomic(&path, |w| {
        w.write_all(b"half a file")?;
        anyhow::bail!("interrupted")
    });
    assert!(r.is_err());
    assert!(!path.exists());
    // The directory made for the output is removed again.
    assert!(!path.parent().unwrap().exists());

    // Success creates it (and the parent directory did get created).
    write_atomic_bytes(&path, b"first version").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"first version");

    // Error with an existing file: the old content stays, no temporary left.
    let r = write_atomic(&path, |w| {
        w.write_all(&vec![b'x'; 100_000])?;
        Err(anyhow::anyhow!("disk full"))
    });
    assert!(r.unwrap_err().to_string().contains("trace.bin"));
    assert_eq!(std::fs::read(&path).unwrap(), b"first version");
    assert_eq!(
        dir_entries(path.parent().unwrap()),
        vec!["trace.bin".to_string()]
    );

    // Success replaces it whole.
    let (_, _, bytes) = small_trace();
    write_atomic(&path, |w| {
        w.write_all(&bytes)?;
        Ok(())
    })
    .unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    assert_eq!(
        dir_entries(path.parent().unwrap()),
        vec!["trace.bin".to_string()]
    );
    assert!(read_items(&std::fs::read(&path).unwrap()).is_ok());

    // A trace written through write_atomic and opened by path.
    let items = random_items(0x5eed_0005, 3, 10);
    let (p, q) = counts(&items);
    let tpath = dir.path().join("t.trace");
    write_atomic(&tpath, |out| {
        let mut w = TraceWriter::new(out, &header(p, q))?;
        for item in &items {
            match item {
                TraceItem::Primitive(p) => w.primitive(p)?,
                TraceItem::Quad(q) => w.quad(q)?,
            }
        }
        w.finish()?;
        Ok(())
    })
    .unwrap();
    let mut r = open_trace(&tpath).unwrap();
    assert_eq!(r.verify_rest().unwrap(), (p, q));
    let e = open_trace(&dir.path().join("missing.trace")).unwrap_err();
    assert!(matches!(e, TraceError::Open { .. }) && e.to_string().contains("missing.trace"));
}

#[cfg(unix)]
#[test]
fn write_atomic_gives_ordinary_permissions() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("report.txt");
    write_atomic_bytes(&path, b"x").unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o644);
}

// ---------------------------------------------------------------------------------------------
// Throwaway timing (no assertion): cargo test --release --test trace_format decode_speed -- --ignored --nocapture

#[test]
#[ignore]
fn decode_speed() {
    let mut rng = Rng(0x5eed_0006);
    let prims = 10_000u64;
    let quads = 20_000_000u64;
    let mut w = TraceWriter::new(Vec::new(), &header(prims, quads)).unwrap();
    for _ in 0..prims {
        w.primitive(&random_primitive(&mut rng)).unwrap();
    }
    for _ in 0..quads {
        w.quad(&random_quad(&mut rng, prims)).unwrap();
    }
    let bytes = w.finish().unwrap();
    for _ in 0..3 {
        let t = std::time::Instant::now();
        let mut r = TraceReader::new(Cursor::new(&bytes)).unwrap();
        let mut n = 0u64;
        let mut cov = 0u64;
        while let Some(c) = r.next_chunk().unwrap() {
            if let TraceChunk::Quads(q) = c {
                n += q.len() as u64;
                cov += q.iter().map(|q| q.coverage as u64).sum::<u64>();
            }
        }
        let s = t.elapsed().as_secs_f64();
        println!(
            "decoded {n} quads ({} MB) in {s:.3} s: {:.1} M quads/s, {:.0} MB/s (checksum {cov})",
            bytes.len() / 1_000_000,
            n as f64 / s / 1e6,
            bytes.len() as f64 / s / 1e6
        );
    }
    let t = std::time::Instant::now();
    let mut r = TraceReader::new(Cursor::new(&bytes)).unwrap();
    let mut n = 0u64;
    while let Some(item) = r.next_item().unwrap() {
        if let TraceItem::Quad(_) = item {
            n += 1;
        }
    }
    let s = t.elapsed().as_secs_f64();
    println!("next_item: {:.1} M quads/s", n as f64 / s / 1e6);

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("speed.trace");
    write_atomic_bytes(&path, &bytes).unwrap();
    let t = std::time::Instant::now();
    let mut r = open_trace(&path).unwrap();
    let (_, n) = r.verify_rest().unwrap();
    let s = t.elapsed().as_secs_f64();
    println!(
        "open_trace (file, page cache): {:.1} M quads/s",
        n as f64 / s / 1e6
    );
}

/// Chunk boundaries of a trace: (start, end) of each chunk after the preamble.
fn chunk_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut out = vec![];
    let mut at = PREAMBLE_SIZE;
    while at < bytes.len() {
        let len = u32::from_le_bytes(bytes[at + 4..at + 8].try_into().unwrap()) as usize;
        let end = at + CHUNK_HEADER_SIZE + len + CHUNK_CRC_SIZE;
        out.push((at, end));
        at = end;
    }
    out
}

#[test]
fn reordered_removed_or_repeated_chunks_are_refused() {
    // The committed checker-plane trace has HEAD, PRIM, three QUAD chunks and END. Every chunk
    // is intact; only their sequence changes. The chained checksums refuse each variant.
    let bytes = std::fs::read(crate::common::trace_path("checker-plane")).unwrap();
    let spans = chunk_spans(&bytes);
    assert_eq!(spans.len(), 6);
    let piece = |i: usize| &bytes[spans[i].0..spans[i].1];
    let assemble = |order: &[usize]| {
        let mut v = bytes[..PREAMBLE_SIZE].to_vec();
        for &i in order {
            v.extend_from_slice(piece(i));
        }
        v
    };
    assert!(texsim::trace::read_all(&assemble(&[0, 1, 2, 3, 4, 5])[..]).is_ok());
    for (what, order) in [
        ("swapped", vec![0, 1, 3, 2, 4, 5]),
        ("removed", vec![0, 1, 2, 4, 5]),
        ("repeated", vec![0, 1, 2, 2, 3, 4, 5]),
    ] {
        let e = texsim::trace::read_all(&assemble(&order)[..]).unwrap_err();
        assert!(
            matches!(e, TraceError::ChecksumMismatch { .. }),
            "{what}: {e}"
        );
    }
}
