//! The corner file: detected corners of a planar chessboard in several views.
//!
//! ```text
//! # comment
//! image_size W H
//! board COLS ROWS SQUARE
//! VIEW CORNER_ID U V
//! …
//! ```
//!
//! Corner `k` of the board is at `(k mod COLS, k div COLS, 0) · SQUARE` in the board frame;
//! `(U, V)` are pixels. Views are numbered by the file (any non-negative integers); rows of a
//! view need not be contiguous. Malformed lines are [`CalibrationError::Parse`] with
//! `file:line`.

use super::CalibrationError;
use nalgebra::{Vector2, Vector3};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// A planar chessboard: `cols × rows` inner corners spaced `square`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Board {
    /// Corners per row.
    pub cols: usize,
    /// Rows of corners.
    pub rows: usize,
    /// Corner spacing (board units, e.g. metres).
    pub square: f64,
}

impl Board {
    /// Number of corners.
    pub fn num_corners(&self) -> usize {
        self.cols * self.rows
    }

    /// Corner `k` in the board frame: `(k mod cols, k div cols, 0) · square`.
    pub fn point(&self, k: usize) -> Vector3<f64> {
        Vector3::new(
            (k % self.cols) as f64 * self.square,
            (k / self.cols) as f64 * self.square,
            0.0,
        )
    }
}

/// One detected corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// Corner index on the board.
    pub id: usize,
    /// Pixel.
    pub uv: Vector2<f64>,
}

/// The corners of one view.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewCorners {
    /// View number from the file.
    pub view: usize,
    /// Corners in file order.
    pub corners: Vec<Corner>,
}

/// A corner file.
#[derive(Debug, Clone, PartialEq)]
pub struct CornerFile {
    /// `(width, height)`.
    pub image_size: (u32, u32),
    /// The board.
    pub board: Board,
    /// Views, sorted by view number.
    pub views: Vec<ViewCorners>,
}

impl CornerFile {
    /// Reads a corner file.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, CalibrationError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| CalibrationError::Io {
            file: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses a corner file; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, CalibrationError> {
        let err = |line: usize, message: String| CalibrationError::Parse {
            file: file.to_string(),
            line,
            message,
        };
        let mut image_size = None;
        let mut board: Option<Board> = None;
        let mut views: BTreeMap<usize, (Vec<Corner>, Vec<bool>)> = BTreeMap::new();
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let content = raw.split('#').next().unwrap_or("").trim();
            if content.is_empty() {
                continue;
            }
            let tok: Vec<&str> = content.split_whitespace().collect();
            let num = |s: &str, what: &str| -> Result<f64, CalibrationError> {
                s.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        err(line, format!("{what}: expected a finite number, got `{s}`"))
                    })
            };
            let int = |s: &str, what: &str| -> Result<usize, CalibrationError> {
                s.parse::<usize>().map_err(|_| {
                    err(
                        line,
                        format!("{what}: expected a non-negative integer, got `{s}`"),
                    )
                })
            };
            match tok[0] {
                "image_size" => {
                    if tok.len() != 3 {
                        return Err(err(line, "expected `image_size W H`".into()));
                    }
                    if image_size.is_some() {
                        return Err(err(line, "duplicate image_size".into()));
                    }
                    let w = int(tok[1], "width")?;
                    let h = int(tok[2], "height")?;
                    if w == 0 || h == 0 || w > u32::MAX as usize || h > u32::MAX as usize {
                        return Err(err(line, "image size out of range".into()));
                    }
                    image_size = Some((w as u32, h as u32));
                }
                "board" => {
                    if tok.len() != 4 {
                        return Err(err(line, "expected `board COLS ROWS SQUARE`".into()));
                    }
                    if board.is_some() {
                        return Err(err(line, "duplicate board".into()));
                    }
                    let cols = int(tok[1], "COLS")?;
                    let rows = int(tok[2], "ROWS")?;
                    let square = num(tok[3], "SQUARE")?;
                    if cols < 2 || rows < 2 || !(square > 0.0) {
                        return Err(err(
                            line,
                            "board needs COLS, ROWS ≥ 2 and SQUARE > 0".into(),
                        ));
                    }
                    board = Some(Board { cols, rows, square });
                }
                _ => {
                    let Some(b) = board else {
                        return Err(err(line, "corner row before the `board` line".into()));
                    };
                    if tok.len() != 4 {
                        return Err(err(line, "expected `VIEW CORNER_ID U V`".into()));
                    }
                    let view = int(tok[0], "VIEW")?;
                    let id = int(tok[1], "CORNER_ID")?;
                    if id >= b.num_corners() {
                        return Err(err(
                            line,
                            format!("corner id {id} outside the {}x{} board", b.cols, b.rows),
                        ));
                    }
                    let uv = Vector2::new(num(tok[2], "U")?, num(tok[3], "V")?);
                    let entry = views
                        .entry(view)
                        .or_insert_with(|| (Vec::new(), vec![false; b.num_corners()]));
                    if entry.1[id] {
                        return Err(err(line, format!("corner {id} of view {view} repeated")));
                    }
                    entry.1[id] = true;
                    entry.0.push(Corner { id, uv });
                }
            }
        }
        let image_size = image_size.ok_or_else(|| err(1, "missing `image_size` line".into()))?;
        let board = board.ok_or_else(|| err(1, "missing `board` line".into()))?;
        Ok(Self {
            image_size,
            board,
            views: views
                .into_iter()
                .map(|(view, (corners, _))| ViewCorners { view, corners })
                .collect(),
        })
    }

    /// The file text (numbers printed so that they read back exactly).
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "image_size {} {}", self.image_size.0, self.image_size.1);
        let _ = writeln!(
            s,
            "board {} {} {:?}",
            self.board.cols, self.board.rows, self.board.square
        );
        for v in &self.views {
            for c in &v.corners {
                let _ = writeln!(s, "{} {} {:?} {:?}", v.view, c.id, c.uv.x, c.uv.y);
            }
        }
        s
    }

    /// Total number of corners over all views.
    pub fn num_observations(&self) -> usize {
        self.views.iter().map(|v| v.corners.len()).sum()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_round_trips() {
        let text = "# c\nimage_size 640 480\nboard 3 2 0.5\n1 0 10.5 20.25 # x\n0 5 1 2\n1 1 3 4\n";
        let f = CornerFile::parse(text, "c.txt").unwrap();
        assert_eq!(f.image_size, (640, 480));
        assert_eq!(f.views.len(), 2);
        assert_eq!(f.views[0].view, 0);
        assert_eq!(f.views[1].corners.len(), 2);
        assert_eq!(f.board.point(5), Vector3::new(1.0, 0.5, 0.0));
        assert_eq!(CornerFile::parse(&f.to_text(), "x").unwrap(), f);
        assert_eq!(f.num_observations(), 3);
    }

    #[test]
    fn malformed_lines_are_errors_with_file_and_line() {
        let cases = [
            ("image_size 640\n", 1),
            ("image_size 640 480\nboard 3 2 0.5\n0 6 1 2\n", 3),
            ("image_size 640 480\n0 0 1 2\n", 2),
            ("image_size 640 480\nboard 3 2 0.5\n0 0 1 nan\n", 3),
            ("image_size 640 480\nboard 3 2 0.5\n0 0 1 2\n0 0 1 2\n", 4),
            ("image_size 640 480\nboard 3 2 -1\n", 2),
            ("board 3 2 1\n", 1),
        ];
        for (text, line) in cases {
            let e = CornerFile::parse(text, "c.txt").unwrap_err();
            assert!(e.to_string().starts_with(&format!("c.txt:{line}:")), "{e}");
        }
    }
}
