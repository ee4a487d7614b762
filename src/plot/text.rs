//! Text with subscripts. plotters has no TeX, so a label is written with `_{…}` marking a
//! subscript (`J_{TUO}`, `ω_{θ}`, `i_{H}`; a `_` without a brace is an underscore, as in metric
//! names) and drawn here: a
//! subscript whose every character has a Unicode subscript form that DejaVu Sans draws (digits,
//! `+ - = ( )`, `a e h i j k l m n o p r s t u v x`, `β γ ρ φ χ`) becomes those characters;
//! any other (capitals, `θ`) is drawn as smaller text set below the baseline. Either way the
//! subscript is a subscript in the picture and a separate piece of text in the SVG.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{DrawResult, FONT};

/// The Unicode subscript form of `c`, where DejaVu Sans has a glyph for it (checked with
/// `fc-query` on DejaVuSans.ttf 2.37: U+2080-208E, U+2090-209C, U+1D62-1D6A, U+2C7C).
pub fn subscript_char(c: char) -> Option<char> {
    Some(match c {
        '0'..='9' => char::from_u32(0x2080 + (c as u32 - '0' as u32))?,
        '+' => '₊',
        '-' | '−' => '₋',
        '=' => '₌',
        '(' => '₍',
        ')' => '₎',
        'a' => 'ₐ',
        'e' => 'ₑ',
        'o' => 'ₒ',
        'x' => 'ₓ',
        'h' => 'ₕ',
        'k' => 'ₖ',
        'l' => 'ₗ',
        'm' => 'ₘ',
        'n' => 'ₙ',
        'p' => 'ₚ',
        's' => 'ₛ',
        't' => 'ₜ',
        'i' => 'ᵢ',
        'r' => 'ᵣ',
        'u' => 'ᵤ',
        'v' => 'ᵥ',
        'j' => 'ⱼ',
        'β' => 'ᵦ',
        'γ' => 'ᵧ',
        'ρ' => 'ᵨ',
        'φ' => 'ᵩ',
        'χ' => 'ᵪ',
        _ => return None,
    })
}

/// One piece of a label: text on the baseline, or a subscript drawn small and lowered.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Piece {
    /// Text on the baseline (Unicode subscripts included).
    Base(String),
    /// A subscript without Unicode forms, drawn smaller and below the baseline.
    Sub(String),
}

/// Splits `s` at its `_{…}` subscripts.
pub fn pieces(s: &str) -> Vec<Piece> {
    let mut out: Vec<Piece> = Vec::new();
    let mut base = String::new();
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        if c != '_' || chars.peek() != Some(&'{') {
            base.push(c);
            continue;
        }
        chars.next();
        let sub: String = chars.by_ref().take_while(|&c| c != '}').collect();
        match sub.chars().map(subscript_char).collect::<Option<String>>() {
            Some(u) => base.push_str(&u),
            None => {
                if !base.is_empty() {
                    out.push(Piece::Base(std::mem::take(&mut base)));
                }
                out.push(Piece::Sub(sub));
            }
        }
    }
    if !base.is_empty() {
        out.push(Piece::Base(base));
    }
    out
}

/// `s` as one plain string (for legends and titles drawn by plotters): Unicode subscripts
/// where they exist, else the subscript after the base.
pub fn plain(s: &str) -> String {
    pieces(s)
        .into_iter()
        .map(|p| match p {
            Piece::Base(t) | Piece::Sub(t) => t,
        })
        .collect()
}

const SUB_SCALE: f64 = 0.72;

fn style(size: f64, sub: bool) -> TextStyle<'static> {
    let size = if sub { size * SUB_SCALE } else { size };
    TextStyle::from((FONT, size).into_font()).color(&BLACK)
}

/// Width and height of `s` at `size` on `area`.
pub fn measure<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &str,
    size: f64,
) -> (u32, u32) {
    let mut w = 0;
    for p in pieces(s) {
        let (t, sub) = match &p {
            Piece::Base(t) => (t, false),
            Piece::Sub(t) => (t, true),
        };
        w += area
            .estimate_text_size(t, &style(size, sub))
            .map_or((0.6 * size * t.chars().count() as f64) as u32, |d| d.0);
    }
    (w, (1.25 * size) as u32)
}

/// How a label is placed relative to its point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Align {
    /// Starts at the point.
    Left,
    /// Centred on the point.
    Centre,
    /// Ends at the point.
    Right,
}

/// Draws `s` at `size` with its vertical centre at `pos.1`, aligned at `pos.0`.
pub fn draw<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &str,
    pos: (i32, i32),
    size: f64,
    align: Align,
) -> DrawResult<DB> {
    let width = measure(area, s, size).0 as i32;
    let mut x = match align {
        Align::Left => pos.0,
        Align::Centre => pos.0 - width / 2,
        Align::Right => pos.0 - width,
    };
    for p in pieces(s) {
        let (t, sub) = match &p {
            Piece::Base(t) => (t.as_str(), false),
            Piece::Sub(t) => (t.as_str(), true),
        };
        let st = style(size, sub).pos(Pos::new(HPos::Left, VPos::Center));
        let y = if sub {
            pos.1 + (0.3 * size) as i32
        } else {
            pos.1
        };
        area.draw(&Text::new(t.to_string(), (x, y), st.clone()))?;
        x += area
            .estimate_text_size(t, &st)
            .map_or((0.6 * size * t.chars().count() as f64) as i32, |d| {
                d.0 as i32
            });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subscripts_become_unicode_where_the_font_has_them() {
        assert_eq!(pieces("n_{k}"), [Piece::Base("nₖ".into())]);
        assert_eq!(pieces("wall_s"), [Piece::Base("wall_s".into())]);
        assert_eq!(pieces("x_{10}"), [Piece::Base("x₁₀".into())]);
        assert_eq!(
            pieces("cost J_{TUO} (lower)"),
            [
                Piece::Base("cost J".into()),
                Piece::Sub("TUO".into()),
                Piece::Base(" (lower)".into())
            ]
        );
        assert_eq!(
            pieces("ω_{θ} = 0"),
            [
                Piece::Base("ω".into()),
                Piece::Sub("θ".into()),
                Piece::Base(" = 0".into())
            ]
        );
        assert_eq!(pieces("rank_"), [Piece::Base("rank_".into())]);
        assert_eq!(plain("J_{TUO}"), "JTUO");
        assert_eq!(plain("trace P_{ll}"), "trace Pₗₗ");
    }
}
