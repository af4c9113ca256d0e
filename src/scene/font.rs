//! A built-in 5×7 bitmap font (upper-case letters, digits, a few marks) for the `text` texture
//! generator, so the puzzle scene needs no font file.

/// Rows of a glyph, top first; bit 4 is the leftmost column.
type Glyph = [u8; 7];

const fn g(rows: [&str; 7]) -> Glyph {
    let mut out = [0u8; 7];
    let mut r = 0;
    while r < 7 {
        let b = rows[r].as_bytes();
        let mut c = 0;
        while c < 5 {
            if b[c] == b'#' {
                out[r] |= 1 << (4 - c);
            }
            c += 1;
        }
        r += 1;
    }
    out
}

const LETTERS: [Glyph; 26] = [
    g([
        ".###.", "#...#", "#...#", "#####", "#...#", "#...#", "#...#",
    ]), // A
    g([
        "####.", "#...#", "#...#", "####.", "#...#", "#...#", "####.",
    ]), // B
    g([
        ".###.", "#...#", "#....", "#....", "#....", "#...#", ".###.",
    ]), // C
    g([
        "####.", "#...#", "#...#", "#...#", "#...#", "#...#", "####.",
    ]), // D
    g([
        "#####", "#....", "#....", "####.", "#....", "#....", "#####",
    ]), // E
    g([
        "#####", "#....", "#....", "####.", "#....", "#....", "#....",
    ]), // F
    g([
        ".###.", "#...#", "#....", "#.###", "#...#", "#...#", ".####",
    ]), // G
    g([
        "#...#", "#...#", "#...#", "#####", "#...#", "#...#", "#...#",
    ]), // H
    g([
        ".###.", "..#..", "..#..", "..#..", "..#..", "..#..", ".###.",
    ]), // I
    g([
        "..###", "...#.", "...#.", "...#.", "...#.", "#..#.", ".##..",
    ]), // J
    g([
        "#...#", "#..#.", "#.#..", "##...", "#.#..", "#..#.", "#...#",
    ]), // K
    g([
        "#....", "#....", "#....", "#....", "#....", "#....", "#####",
    ]), // L
    g([
        "#...#", "##.##", "#.#.#", "#.#.#", "#...#", "#...#", "#...#",
    ]), // M
    g([
        "#...#", "#...#", "##..#", "#.#.#", "#..##", "#...#", "#...#",
    ]), // N
    g([
        ".###.", "#...#", "#...#", "#...#", "#...#", "#...#", ".###.",
    ]), // O
    g([
        "####.", "#...#", "#...#", "####.", "#....", "#....", "#....",
    ]), // P
    g([
        ".###.", "#...#", "#...#", "#...#", "#.#.#", "#..#.", ".##.#",
    ]), // Q
    g([
        "####.", "#...#", "#...#", "####.", "#.#..", "#..#.", "#...#",
    ]), // R
    g([
        ".####", "#....", "#....", ".###.", "....#", "....#", "####.",
    ]), // S
    g([
        "#####", "..#..", "..#..", "..#..", "..#..", "..#..", "..#..",
    ]), // T
    g([
        "#...#", "#...#", "#...#", "#...#", "#...#", "#...#", ".###.",
    ]), // U
    g([
        "#...#", "#...#", "#...#", "#...#", "#...#", ".#.#.", "..#..",
    ]), // V
    g([
        "#...#", "#...#", "#...#", "#.#.#", "#.#.#", "#.#.#", ".#.#.",
    ]), // W
    g([
        "#...#", "#...#", ".#.#.", "..#..", ".#.#.", "#...#", "#...#",
    ]), // X
    g([
        "#...#", "#...#", ".#.#.", "..#..", "..#..", "..#..", "..#..",
    ]), // Y
    g([
        "#####", "....#", "...#.", "..#..", ".#...", "#....", "#####",
    ]), // Z
];

const DIGITS: [Glyph; 10] = [
    g([
        ".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###.",
    ]), // 0
    g([
        "..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###.",
    ]), // 1
    g([
        ".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####",
    ]), // 2
    g([
        "#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###.",
    ]), // 3
    g([
        "...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#.",
    ]), // 4
    g([
        "#####", "#....", "####.", "....#", "....#", "#...#", ".###.",
    ]), // 5
    g([
        "..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###.",
    ]), // 6
    g([
        "#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#...",
    ]), // 7
    g([
        ".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###.",
    ]), // 8
    g([
        ".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##..",
    ]), // 9
];

const BLANK: Glyph = [0; 7];
const DOT: Glyph = g([
    ".....", ".....", ".....", ".....", ".....", ".##..", ".##..",
]);
const BANG: Glyph = g([
    "..#..", "..#..", "..#..", "..#..", "..#..", ".....", "..#..",
]);
const QUESTION: Glyph = g([
    ".###.", "#...#", "....#", "...#.", "..#..", ".....", "..#..",
]);
const DASH: Glyph = g([
    ".....", ".....", ".....", ".###.", ".....", ".....", ".....",
]);

/// Glyph width and height in font pixels, and the advance (one blank column between glyphs).
pub const GLYPH_W: u32 = 5;
pub const GLYPH_H: u32 = 7;
pub const ADVANCE: u32 = 6;

/// The glyph of a character; `None` for characters the font lacks.
pub fn glyph(c: char) -> Option<Glyph> {
    match c.to_ascii_uppercase() {
        'A'..='Z' => Some(LETTERS[(c.to_ascii_uppercase() as u8 - b'A') as usize]),
        '0'..='9' => Some(DIGITS[(c as u8 - b'0') as usize]),
        ' ' => Some(BLANK),
        '.' => Some(DOT),
        '!' => Some(BANG),
        '?' => Some(QUESTION),
        '-' => Some(DASH),
        _ => None,
    }
}

/// Whether font pixel (x, y) of the text (one line, glyphs at `ADVANCE` spacing) is set.
pub fn text_pixel(text: &[Glyph], x: u32, y: u32) -> bool {
    let (gi, gx) = ((x / ADVANCE) as usize, x % ADVANCE);
    gi < text.len() && gx < GLYPH_W && y < GLYPH_H && text[gi][y as usize] >> (4 - gx) & 1 == 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glyphs_are_distinct_and_cover_the_alphabet() {
        let all: Vec<Glyph> = ('A'..='Z')
            .chain('0'..='9')
            .map(|c| glyph(c).unwrap())
            .collect();
        for i in 0..all.len() {
            assert_ne!(all[i], BLANK);
            for j in 0..i {
                // O and 0 share a shape in many fonts; this one has a slash in 0.
                assert_ne!(all[i], all[j], "glyphs {i} and {j} are equal");
            }
        }
        assert!(glyph('~').is_none());
        assert_eq!(glyph('e'), glyph('E'));
    }

    #[test]
    fn text_pixels_follow_the_advance() {
        let t = [glyph('I').unwrap(), glyph('L').unwrap()];
        // 'I' column 2 is set on every row; column 5 is the gap; 'L' starts at column 6.
        assert!((0..7).all(|y| text_pixel(&t, 2, y)));
        assert!((0..7).all(|y| !text_pixel(&t, 5, y)));
        assert!((0..7).all(|y| text_pixel(&t, 6, y)));
        assert!(!text_pixel(&t, 12, 0));
    }
}
