//! Text on pictures: a 5 × 7 pixel font of lower-case letters, digits and the punctuation the
//! labels use (upper-case letters are drawn lower-case), so that no font file or font crate is
//! needed. Each glyph is seven rows of five columns, `#` for ink.

use super::Canvas;

/// Glyph cell: 5 columns and a gap, 7 rows and two gaps.
pub const GLYPH_W: usize = 6;
pub const GLYPH_H: usize = 9;

const GLYPHS: &[(char, &str)] = &[
    ('a', ".....|.....|.###.|....#|.####|#...#|.####"),
    ('b', "#....|#....|####.|#...#|#...#|#...#|####."),
    ('c', ".....|.....|.###.|#....|#....|#...#|.###."),
    ('d', "....#|....#|.####|#...#|#...#|#...#|.####"),
    ('e', ".....|.....|.###.|#...#|#####|#....|.###."),
    ('f', "..##.|.#..#|.#...|###..|.#...|.#...|.#..."),
    ('g', ".....|.####|#...#|#...#|.####|....#|.###."),
    ('h', "#....|#....|#.##.|##..#|#...#|#...#|#...#"),
    ('i', "..#..|.....|.##..|..#..|..#..|..#..|.###."),
    ('j', "...#.|.....|..##.|...#.|...#.|#..#.|.##.."),
    ('k', "#....|#....|#..#.|#.#..|##...|#.#..|#..#."),
    ('l', ".##..|..#..|..#..|..#..|..#..|..#..|.###."),
    ('m', ".....|.....|##.#.|#.#.#|#.#.#|#...#|#...#"),
    ('n', ".....|.....|#.##.|##..#|#...#|#...#|#...#"),
    ('o', ".....|.....|.###.|#...#|#...#|#...#|.###."),
    ('p', ".....|.....|####.|#...#|####.|#....|#...."),
    ('q', ".....|.....|.####|#...#|.####|....#|....#"),
    ('r', ".....|.....|#.##.|##..#|#....|#....|#...."),
    ('s', ".....|.....|.####|#....|.###.|....#|####."),
    ('t', ".#...|.#...|###..|.#...|.#...|.#..#|..##."),
    ('u', ".....|.....|#...#|#...#|#...#|#..##|.##.#"),
    ('v', ".....|.....|#...#|#...#|#...#|.#.#.|..#.."),
    ('w', ".....|.....|#...#|#...#|#.#.#|#.#.#|.#.#."),
    ('x', ".....|.....|#...#|.#.#.|..#..|.#.#.|#...#"),
    ('y', ".....|.....|#...#|#...#|.####|....#|.###."),
    ('z', ".....|.....|#####|...#.|..#..|.#...|#####"),
    ('0', ".###.|#...#|#..##|#.#.#|##..#|#...#|.###."),
    ('1', "..#..|.##..|..#..|..#..|..#..|..#..|.###."),
    ('2', ".###.|#...#|....#|...#.|..#..|.#...|#####"),
    ('3', "#####|...#.|..#..|...#.|....#|#...#|.###."),
    ('4', "...#.|..##.|.#.#.|#..#.|#####|...#.|...#."),
    ('5', "#####|#....|####.|....#|....#|#...#|.###."),
    ('6', "..##.|.#...|#....|####.|#...#|#...#|.###."),
    ('7', "#####|....#|...#.|..#..|.#...|.#...|.#..."),
    ('8', ".###.|#...#|#...#|.###.|#...#|#...#|.###."),
    ('9', ".###.|#...#|#...#|.####|....#|...#.|.##.."),
    ('.', ".....|.....|.....|.....|.....|.##..|.##.."),
    (',', ".....|.....|.....|.....|.##..|..#..|.#..."),
    ('(', "...#.|..#..|.#...|.#...|.#...|..#..|...#."),
    (')', ".#...|..#..|...#.|...#.|...#.|..#..|.#..."),
    ('/', ".....|....#|...#.|..#..|.#...|#....|....."),
    ('-', ".....|.....|.....|#####|.....|.....|....."),
    ('+', ".....|..#..|..#..|#####|..#..|..#..|....."),
    ('=', ".....|.....|#####|.....|#####|.....|....."),
    (':', ".....|.##..|.##..|.....|.##..|.##..|....."),
    ('%', "##...|##..#|...#.|..#..|.#...|#..##|...##"),
    ('_', ".....|.....|.....|.....|.....|.....|#####"),
    ('>', ".#...|..#..|...#.|....#|...#.|..#..|.#..."),
    ('<', "...#.|..#..|.#...|#....|.#...|..#..|...#."),
];

/// The rows of `c`'s glyph, bit 4 the leftmost column; a character without one is drawn as a
/// box, so that a missing glyph shows instead of vanishing.
fn glyph(c: char) -> [u8; 7] {
    if c == ' ' {
        return [0; 7];
    }
    let lower = c.to_ascii_lowercase();
    let Some((_, rows)) = GLYPHS.iter().find(|(g, _)| *g == lower) else {
        return [0b11111, 0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b11111];
    };
    let mut out = [0u8; 7];
    for (row, bits) in out.iter_mut().zip(rows.split('|')) {
        *row = bits.bytes().fold(0, |acc, b| (acc << 1) | u8::from(b == b'#'));
    }
    out
}

/// The width in pixels of `text` at `scale`.
pub fn text_width(text: &str, scale: usize) -> usize {
    text.chars().count() * GLYPH_W * scale
}

impl Canvas {
    /// Writes `text` with its top-left corner at (`x`, `y`), each font pixel `scale` pixels wide.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: usize, colour: [u8; 3]) {
        let s = scale as i64;
        for (n, c) in text.chars().enumerate() {
            let left = x + (n * GLYPH_W * scale) as i64;
            for (row, bits) in glyph(c).iter().enumerate() {
                for col in 0..5 {
                    if bits & (0b10000 >> col) != 0 {
                        self.fill_rect(left + col * s, y + row as i64 * s, s, s, colour);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_glyph_is_seven_rows_of_five() {
        for (c, rows) in GLYPHS {
            let rows: Vec<&str> = rows.split('|').collect();
            assert_eq!(rows.len(), 7, "{c}");
            assert!(rows.iter().all(|r| r.len() == 5 && r.bytes().all(|b| b == b'#' || b == b'.')), "{c}");
        }
    }

    #[test]
    fn text_is_drawn_where_asked() {
        // "1" at scale 2: its stem is column 2 of the glyph, rows 0-6, so x 4-5 from the left.
        let mut canvas = Canvas::new(20, 20);
        canvas.text(1, 2, "1", 2, [255, 255, 255]);
        let ink = |x: usize, y: usize| canvas.rgb[(y * 20 + x) * 3] == 255;
        assert!(ink(1 + 4, 2 + 6) && ink(1 + 5, 2 + 6));
        // The glyph's bottom row is its serif, columns 1-3: pixels 2-7; column 0 stays empty.
        assert!(ink(1 + 2, 2 + 12) && !ink(1, 2 + 12));
        // Nothing below the glyph, and "A" is drawn as "a".
        assert!((0..20).all(|x| !ink(x, 17)));
        assert_eq!(glyph('A'), glyph('a'));
        assert_eq!(text_width("ab c", 2), 48);
    }
}
