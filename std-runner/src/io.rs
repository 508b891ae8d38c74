//! Text formats read and written by the command line.

use confluent_core::PeriodicBox;
use std::fmt;

/// Cells read from a `confluent forces` input file.
#[derive(Debug, Clone, PartialEq)]
pub struct PointFile {
    /// The periodic box.
    pub bx: PeriodicBox,
    /// x, wrapped into the box.
    pub x: Vec<f64>,
    /// y, wrapped into the box.
    pub y: Vec<f64>,
    /// Shape index of each cell (its preferred perimeter is `p0 sqrt(A_0)`).
    pub p0: Vec<f64>,
    /// 1-based line number of each cell, for error messages.
    pub lines: Vec<usize>,
}

/// A malformed input file: the line and what is wrong with it.
#[derive(Debug, Clone, PartialEq)]
pub struct ParseError {
    /// 1-based line number (0: the file as a whole).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}", self.message)
        } else {
            write!(f, "line {}: {}", self.line, self.message)
        }
    }
}

impl std::error::Error for ParseError {}

fn err(line: usize, message: impl Into<String>) -> ParseError {
    ParseError {
        line,
        message: message.into(),
    }
}

fn number(line: usize, field: &str, token: &str) -> Result<f64, ParseError> {
    let v: f64 = token
        .parse()
        .map_err(|_| err(line, format!("{field} `{token}` is not a number")))?;
    if !v.is_finite() {
        return Err(err(line, format!("{field} `{token}` is not finite")));
    }
    Ok(v)
}

/// Parses the `forces` input: `#` comment lines (and blank lines) anywhere; a header
/// `N Lx [Ly]`; then `N` lines `x y p0`. Coordinates may lie outside the box: they
/// are wrapped periodically.
pub fn parse_point_file(text: &str) -> Result<PointFile, ParseError> {
    let mut rows = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let (hl, header) = rows
        .next()
        .ok_or_else(|| err(0, "empty input: expected a header line `N Lx [Ly]`"))?;
    let h: Vec<&str> = header.split_whitespace().collect();
    if !(2..=3).contains(&h.len()) {
        return Err(err(
            hl,
            format!("header must be `N Lx [Ly]`, found {} fields", h.len()),
        ));
    }
    let n: usize = h[0].parse().map_err(|_| {
        err(
            hl,
            format!("cell count `{}` is not a non-negative integer", h[0]),
        )
    })?;
    let lx = number(hl, "Lx", h[1])?;
    let ly = if h.len() == 3 {
        number(hl, "Ly", h[2])?
    } else {
        lx
    };
    let bx = PeriodicBox::new(lx, ly).map_err(|e| err(hl, e.to_string()))?;
    // Reserve for the rows the text can hold, not for what the header claims (a
    // header of 2^64 - 1 cells must be an error, not an allocation failure).
    let cap = n.min(text.len() / 6 + 1);
    let mut out = PointFile {
        bx,
        x: Vec::with_capacity(cap),
        y: Vec::with_capacity(cap),
        p0: Vec::with_capacity(cap),
        lines: Vec::with_capacity(cap),
    };
    for (ln, row) in rows {
        if out.x.len() == n {
            return Err(err(
                ln,
                format!("more than the {n} cell lines the header announces"),
            ));
        }
        let f: Vec<&str> = row.split_whitespace().collect();
        if f.len() != 3 {
            return Err(err(
                ln,
                format!("expected `x y p0`, found {} fields", f.len()),
            ));
        }
        let x = number(ln, "x", f[0])?;
        let y = number(ln, "y", f[1])?;
        let p0 = number(ln, "p0", f[2])?;
        out.x.push(wrap(x, lx));
        out.y.push(wrap(y, ly));
        out.p0.push(p0);
        out.lines.push(ln);
    }
    if out.x.len() != n {
        return Err(err(
            0,
            format!("header announces {n} cells, file has {}", out.x.len()),
        ));
    }
    Ok(out)
}

/// `v` wrapped into `[0, l)`: how a `forces` input's coordinates (a file's or a
/// host's arrays) enter the box. The `% l` folds the one value `rem_euclid` can
/// round up to `l` itself (a tiny negative `v`) back to 0.
pub fn wrap(v: f64, l: f64) -> f64 {
    v.rem_euclid(l) % l
}

/// Shortest decimal that reads back as the same `f64`.
pub fn fmt_f64(v: f64) -> String {
    let s = format!("{v}");
    if s.len() > 24 { format!("{v:e}") } else { s }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_comments_header_and_rows() {
        let f = parse_point_file("# hi\n3 2\n0 0 3.8\n# mid\n1 1 3.9\n2.5 -0.5 4\n").unwrap();
        assert_eq!(f.x, vec![0.0, 1.0, 0.5]);
        assert_eq!(f.y, vec![0.0, 1.0, 1.5]);
        assert_eq!(f.lines, vec![3, 5, 6]);
        assert_eq!(f.bx.ly(), 2.0);
    }

    #[test]
    fn errors_name_the_line() {
        let cases = [
            ("", 0, "empty"),
            ("3\n", 1, "header"),
            ("x 2\n", 1, "cell count"),
            ("1 -2\n0 0 1\n", 1, "positive"),
            ("1 2\n0 nan 1\n", 2, "not finite"),
            ("1 2\n0 zz 1\n", 2, "not a number"),
            ("1 2\n0 1\n", 2, "expected"),
            ("1 2\n0 1 3\n1 1 3\n", 3, "more than"),
            ("2 2\n0 1 3\n", 0, "announces 2"),
            (
                "18446744073709551615 2\n0 1 3\n",
                0,
                "announces 18446744073709551615",
            ),
            ("5000000000 2\n0 1 3\n", 0, "announces 5000000000"),
            ("184467440737095516150 2\n", 1, "cell count"),
        ];
        for (text, line, what) in cases {
            let e = parse_point_file(text).unwrap_err();
            assert_eq!(e.line, line, "{text:?}: {e}");
            assert!(e.message.contains(what), "{text:?}: {e}");
        }
    }

    #[test]
    fn numbers_round_trip() {
        for v in [
            0.1,
            -1.0 / 3.0,
            1e-300,
            6.02e23,
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
        ] {
            assert_eq!(fmt_f64(v).parse::<f64>().unwrap().to_bits(), v.to_bits());
        }
    }
}
