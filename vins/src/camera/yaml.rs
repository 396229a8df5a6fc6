//! A small, tolerant parser for the YAML subset of calibration files: OpenCV's `FileStorage`
//! YAML (`%YAML:1.0` header, `!!opencv-matrix` tags), EuRoC's `sensor.yaml` and Kalibr's
//! `camchain.yaml`.
//!
//! Supported: block mappings and block sequences by indentation (a sequence may sit at the
//! indentation of its key, as Kalibr writes it), flow sequences and mappings (`[1, 2]`,
//! `{a: 1}`) that may span lines, plain and quoted scalars, `#` comments, tags (kept, not
//! interpreted), directives (`%…`) and document markers (`---`). Not supported: anchors,
//! aliases, multi-line scalars, several documents. Every node records its 1-based line so
//! that readers can report `file:line`.
//!
//! Generic YAML parsers are a poor fit here: `%YAML:1.0` is not a valid YAML directive (YAML
//! wants `%YAML 1.0`) and `!!opencv-matrix` is a local tag that a serde mapping cannot see.

use std::fmt;

/// A parsed value.
#[derive(Debug, Clone, PartialEq)]
pub enum YamlValue {
    /// A scalar, unquoted (an empty value is the empty string).
    Scalar(String),
    /// A sequence.
    Sequence(Vec<YamlNode>),
    /// A mapping, in file order.
    Mapping(Vec<(String, YamlNode)>),
}

/// A value with its line and optional tag.
#[derive(Debug, Clone, PartialEq)]
pub struct YamlNode {
    /// The value.
    pub value: YamlValue,
    /// 1-based line where the value starts.
    pub line: usize,
    /// The tag, e.g. `!!opencv-matrix`.
    pub tag: Option<String>,
}

/// A syntax or type error at a line.
#[derive(Debug, Clone, PartialEq)]
pub struct YamlError {
    /// 1-based line.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for YamlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}", self.line, self.message)
    }
}

impl std::error::Error for YamlError {}

fn err<T>(line: usize, message: impl Into<String>) -> Result<T, YamlError> {
    Err(YamlError {
        line,
        message: message.into(),
    })
}

impl YamlNode {
    /// The value of `key` in a mapping.
    pub fn get(&self, key: &str) -> Option<&YamlNode> {
        match &self.value {
            YamlValue::Mapping(m) => m.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The value of `key`, or an error naming the key at this node's line.
    pub fn require(&self, key: &str) -> Result<&YamlNode, YamlError> {
        self.get(key).ok_or(YamlError {
            line: self.line,
            message: format!("missing key `{key}`"),
        })
    }

    /// The entries of a mapping (empty for other values).
    pub fn entries(&self) -> &[(String, YamlNode)] {
        match &self.value {
            YamlValue::Mapping(m) => m,
            _ => &[],
        }
    }

    /// The scalar text.
    pub fn as_str(&self) -> Result<&str, YamlError> {
        match &self.value {
            YamlValue::Scalar(s) => Ok(s),
            _ => err(self.line, "expected a scalar"),
        }
    }

    /// The scalar as a finite number.
    pub fn as_f64(&self) -> Result<f64, YamlError> {
        let s = self.as_str()?;
        match s.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => err(self.line, format!("expected a finite number, got `{s}`")),
        }
    }

    /// The scalar as a non-negative integer.
    pub fn as_u32(&self) -> Result<u32, YamlError> {
        let s = self.as_str()?;
        s.trim().parse::<u32>().or_else(|_| {
            err(
                self.line,
                format!("expected a non-negative integer, got `{s}`"),
            )
        })
    }

    /// A sequence of numbers (flow `[…]` or block).
    pub fn as_f64_vec(&self) -> Result<Vec<f64>, YamlError> {
        match &self.value {
            YamlValue::Sequence(items) => items.iter().map(YamlNode::as_f64).collect(),
            _ => err(self.line, "expected a sequence of numbers"),
        }
    }

    /// A sequence of sequences of numbers, flattened row by row, with the row count.
    pub fn as_f64_rows(&self) -> Result<(usize, Vec<f64>), YamlError> {
        match &self.value {
            YamlValue::Sequence(rows) => {
                let mut out = Vec::new();
                for r in rows {
                    out.extend(r.as_f64_vec()?);
                }
                Ok((rows.len(), out))
            }
            _ => err(self.line, "expected a sequence of rows"),
        }
    }

    /// An OpenCV matrix (`rows`, `cols`, `data`; the `!!opencv-matrix` tag is optional, as in
    /// EuRoC's files): `(rows, cols, row-major data)`, the data length checked.
    pub fn as_opencv_matrix(&self) -> Result<(usize, usize, Vec<f64>), YamlError> {
        let rows = self.require("rows")?.as_u32()? as usize;
        let cols = self.require("cols")?.as_u32()? as usize;
        let data_node = self.require("data")?;
        let data = data_node.as_f64_vec()?;
        if data.len() != rows * cols {
            return err(
                data_node.line,
                format!("{rows}x{cols} matrix has {} values", data.len()),
            );
        }
        Ok((rows, cols, data))
    }
}

/// One significant line: number, indentation, content without comment.
#[derive(Debug, Clone)]
struct Line {
    number: usize,
    indent: usize,
    text: String,
}

/// Removes a `#` comment that is not inside quotes (a `#` must follow whitespace or start the
/// line, as in YAML).
fn strip_comment(s: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut prev_space = true;
    for (i, c) in s.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' && prev_space => return &s[..i],
            None => {}
        }
        prev_space = c.is_whitespace();
    }
    s
}

/// Parses a document.
pub fn parse(text: &str) -> Result<YamlNode, YamlError> {
    let mut lines = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let number = i + 1;
        if raw.contains('\t') && raw.trim_start().starts_with('\t') {
            return err(number, "tab used for indentation");
        }
        let content = strip_comment(raw).trim_end();
        let trimmed = content.trim_start();
        if trimmed.is_empty()
            || (trimmed.starts_with('%') && content.len() == trimmed.len())
            || trimmed == "---"
            || trimmed == "..."
        {
            continue;
        }
        lines.push(Line {
            number,
            indent: content.len() - trimmed.len(),
            text: trimmed.to_string(),
        });
    }
    let mut parser = Parser { lines, pos: 0 };
    let Some(first) = parser.lines.first() else {
        return Ok(YamlNode {
            value: YamlValue::Mapping(Vec::new()),
            line: 1,
            tag: None,
        });
    };
    let indent = first.indent;
    let root = parser.block(indent)?;
    if let Some(l) = parser.lines.get(parser.pos) {
        return err(l.number, "unexpected indentation");
    }
    Ok(root)
}

struct Parser {
    lines: Vec<Line>,
    pos: usize,
}

fn is_seq_item(text: &str) -> bool {
    text == "-" || text.starts_with("- ")
}

/// Splits `key: value` at the first `:` followed by a space or the end, outside quotes and
/// brackets.
fn split_key(text: &str) -> Option<(String, &str)> {
    let mut quote: Option<char> = None;
    let mut depth = 0i32;
    let bytes: Vec<char> = text.chars().collect();
    let mut byte_pos = 0;
    for (i, &c) in bytes.iter().enumerate() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None => match c {
                '"' | '\'' => quote = Some(c),
                '[' | '{' => depth += 1,
                ']' | '}' => depth -= 1,
                ':' if depth == 0 => {
                    let next = bytes.get(i + 1);
                    if next.is_none() || next.is_some_and(|n| n.is_whitespace()) {
                        let key = unquote(text[..byte_pos].trim());
                        return Some((key, text[byte_pos + 1..].trim()));
                    }
                }
                _ => {}
            },
        }
        byte_pos += c.len_utf8();
    }
    None
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    if s.len() >= 2
        && ((s.starts_with('"') && s.ends_with('"')) || (s.starts_with('\'') && s.ends_with('\'')))
    {
        s[1..s.len() - 1].to_string()
    } else {
        s.to_string()
    }
}

/// Splits a leading tag (`!!opencv-matrix rest`) off a value.
fn split_tag(value: &str) -> (Option<String>, &str) {
    if value.starts_with('!') {
        match value.find(char::is_whitespace) {
            Some(i) => (Some(value[..i].to_string()), value[i..].trim()),
            None => (Some(value.to_string()), ""),
        }
    } else {
        (None, value)
    }
}

impl Parser {
    fn block(&mut self, indent: usize) -> Result<YamlNode, YamlError> {
        let Some(first) = self.lines.get(self.pos) else {
            return err(0, "unexpected end of file");
        };
        if is_seq_item(&first.text) {
            self.sequence(indent)
        } else {
            self.mapping(indent)
        }
    }

    fn sequence(&mut self, indent: usize) -> Result<YamlNode, YamlError> {
        let line0 = self.lines[self.pos].number;
        let mut items = Vec::new();
        while let Some(l) = self.lines.get(self.pos).cloned() {
            if l.indent < indent || (l.indent == indent && !is_seq_item(&l.text)) {
                break;
            }
            if l.indent > indent {
                return err(l.number, "unexpected indentation in a sequence");
            }
            let rest = l.text[1..].trim_start();
            if rest.is_empty() {
                self.pos += 1;
                match self.lines.get(self.pos) {
                    Some(n) if n.indent > indent => {
                        let child_indent = n.indent;
                        items.push(self.block(child_indent)?);
                    }
                    _ => items.push(scalar_node(String::new(), l.number, None)),
                }
            } else if split_key(rest).is_some() || is_seq_item(rest) {
                // `- key: value` starts a mapping (or `- - x` a sequence) indented at the
                // position of its first key.
                let offset = l.text.len() - rest.len();
                self.lines[self.pos] = Line {
                    number: l.number,
                    indent: indent + offset,
                    text: rest.to_string(),
                };
                items.push(self.block(indent + offset)?);
            } else {
                self.pos += 1;
                items.push(self.inline_value(rest, l.number, None)?);
            }
        }
        Ok(YamlNode {
            value: YamlValue::Sequence(items),
            line: line0,
            tag: None,
        })
    }

    fn mapping(&mut self, indent: usize) -> Result<YamlNode, YamlError> {
        let line0 = self.lines[self.pos].number;
        let mut entries: Vec<(String, YamlNode)> = Vec::new();
        while let Some(l) = self.lines.get(self.pos).cloned() {
            if l.indent < indent {
                break;
            }
            if l.indent > indent {
                return err(l.number, "unexpected indentation");
            }
            if is_seq_item(&l.text) {
                return err(l.number, "sequence item where a mapping key was expected");
            }
            let Some((key, value)) = split_key(&l.text) else {
                return err(l.number, format!("expected `key: value`, got `{}`", l.text));
            };
            if entries.iter().any(|(k, _)| *k == key) {
                return err(l.number, format!("duplicate key `{key}`"));
            }
            self.pos += 1;
            let (tag, value) = split_tag(value);
            let node = if value.is_empty() {
                match self.lines.get(self.pos) {
                    Some(n) if n.indent > indent => {
                        let child_indent = n.indent;
                        let mut node = self.block(child_indent)?;
                        node.tag = tag;
                        node
                    }
                    Some(n) if n.indent == indent && is_seq_item(&n.text) => {
                        let mut node = self.sequence(indent)?;
                        node.tag = tag;
                        node
                    }
                    _ => scalar_node(String::new(), l.number, tag),
                }
            } else {
                self.inline_value(value, l.number, tag)?
            };
            entries.push((key, node));
        }
        Ok(YamlNode {
            value: YamlValue::Mapping(entries),
            line: line0,
            tag: None,
        })
    }

    /// A value on the key's line: a flow collection (continued on following lines until its
    /// brackets balance) or a scalar.
    fn inline_value(
        &mut self,
        value: &str,
        line: usize,
        tag: Option<String>,
    ) -> Result<YamlNode, YamlError> {
        if value.starts_with('[') || value.starts_with('{') {
            let mut text = value.to_string();
            while !balanced(&text) {
                let Some(next) = self.lines.get(self.pos) else {
                    return err(line, "unterminated flow collection");
                };
                text.push(' ');
                text.push_str(&next.text);
                self.pos += 1;
            }
            let chars: Vec<char> = text.chars().collect();
            let mut i = 0;
            let mut node = flow(&chars, &mut i, line)?;
            skip_ws(&chars, &mut i);
            if i != chars.len() {
                return err(line, "text after a flow collection");
            }
            node.tag = tag;
            Ok(node)
        } else {
            Ok(scalar_node(unquote(value), line, tag))
        }
    }
}

fn scalar_node(s: String, line: usize, tag: Option<String>) -> YamlNode {
    YamlNode {
        value: YamlValue::Scalar(s),
        line,
        tag,
    }
}

fn balanced(text: &str) -> bool {
    let mut depth = 0i32;
    let mut quote: Option<char> = None;
    for c in text.chars() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None => match c {
                '"' | '\'' => quote = Some(c),
                '[' | '{' => depth += 1,
                ']' | '}' => depth -= 1,
                _ => {}
            },
        }
    }
    depth <= 0
}

fn skip_ws(c: &[char], i: &mut usize) {
    while *i < c.len() && c[*i].is_whitespace() {
        *i += 1;
    }
}

fn flow(c: &[char], i: &mut usize, line: usize) -> Result<YamlNode, YamlError> {
    skip_ws(c, i);
    match c.get(*i) {
        Some('[') => {
            *i += 1;
            let mut items = Vec::new();
            loop {
                skip_ws(c, i);
                if c.get(*i) == Some(&']') {
                    *i += 1;
                    break;
                }
                items.push(flow(c, i, line)?);
                skip_ws(c, i);
                match c.get(*i) {
                    Some(',') => *i += 1,
                    Some(']') => {
                        *i += 1;
                        break;
                    }
                    _ => return err(line, "expected `,` or `]` in a flow sequence"),
                }
            }
            Ok(YamlNode {
                value: YamlValue::Sequence(items),
                line,
                tag: None,
            })
        }
        Some('{') => {
            *i += 1;
            let mut entries = Vec::new();
            loop {
                skip_ws(c, i);
                if c.get(*i) == Some(&'}') {
                    *i += 1;
                    break;
                }
                let key = flow_scalar(c, i, &[':'])?;
                if c.get(*i) != Some(&':') {
                    return err(line, "expected `:` in a flow mapping");
                }
                *i += 1;
                let value = flow(c, i, line)?;
                entries.push((key, value));
                skip_ws(c, i);
                match c.get(*i) {
                    Some(',') => *i += 1,
                    Some('}') => {
                        *i += 1;
                        break;
                    }
                    _ => return err(line, "expected `,` or `}` in a flow mapping"),
                }
            }
            Ok(YamlNode {
                value: YamlValue::Mapping(entries),
                line,
                tag: None,
            })
        }
        Some(_) => Ok(scalar_node(flow_scalar(c, i, &[])?, line, None)),
        None => err(line, "unexpected end of a flow collection"),
    }
}

/// A scalar inside a flow collection, ending at `,`, `]`, `}` (or one of `stop`).
fn flow_scalar(c: &[char], i: &mut usize, stop: &[char]) -> Result<String, YamlError> {
    skip_ws(c, i);
    if let Some(&q) = c.get(*i).filter(|&&q| q == '"' || q == '\'') {
        *i += 1;
        let start = *i;
        while *i < c.len() && c[*i] != q {
            *i += 1;
        }
        let s: String = c[start..(*i).min(c.len())].iter().collect();
        *i += 1;
        skip_ws(c, i);
        return Ok(s);
    }
    let start = *i;
    while *i < c.len() && !matches!(c[*i], ',' | ']' | '}') && !stop.contains(&c[*i]) {
        *i += 1;
    }
    Ok(c[start..*i].iter().collect::<String>().trim().to_string())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn opencv_header_tags_and_multiline_flow() {
        let text = "%YAML:1.0\n# c\nmodel_type: PINHOLE  # trailing\nname: \"a # b\"\nm: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data: [1, 2,\n      3, 4e-1]\nnested:\n  a: 1\n  b: [x, 'y']\n";
        let doc = parse(text).unwrap();
        assert_eq!(
            doc.require("model_type").unwrap().as_str().unwrap(),
            "PINHOLE"
        );
        assert_eq!(doc.require("name").unwrap().as_str().unwrap(), "a # b");
        let m = doc.require("m").unwrap();
        assert_eq!(m.tag.as_deref(), Some("!!opencv-matrix"));
        assert_eq!(
            m.as_opencv_matrix().unwrap(),
            (2, 2, vec![1.0, 2.0, 3.0, 0.4])
        );
        assert_eq!(m.line, 6);
        assert_eq!(
            doc.require("nested")
                .unwrap()
                .require("a")
                .unwrap()
                .as_f64()
                .unwrap(),
            1.0
        );
    }

    #[test]
    fn kalibr_sequences_at_key_indentation() {
        let text = "cam0:\n  T_cam_imu:\n  - [1, 0]\n  - [0, 1]\n  intrinsics: [1, 2]\n  list:\n    - a: 1\n      b: 2\n    - c\n";
        let doc = parse(text).unwrap();
        let cam = doc.require("cam0").unwrap();
        assert_eq!(
            cam.require("T_cam_imu").unwrap().as_f64_rows().unwrap(),
            (2, vec![1.0, 0.0, 0.0, 1.0])
        );
        assert_eq!(
            cam.require("intrinsics").unwrap().as_f64_vec().unwrap(),
            vec![1.0, 2.0]
        );
        let YamlValue::Sequence(items) = &cam.require("list").unwrap().value else {
            panic!("not a sequence");
        };
        assert_eq!(items[0].require("b").unwrap().as_f64().unwrap(), 2.0);
        assert_eq!(items[1].as_str().unwrap(), "c");
    }

    #[test]
    fn errors_name_the_line() {
        assert_eq!(parse("a: 1\n   b: 2\n").unwrap_err().line, 2);
        assert_eq!(parse("a: 1\nno colon here\n").unwrap_err().line, 2);
        assert_eq!(parse("a: [1, 2\n").unwrap_err().line, 1);
        assert_eq!(parse("a: 1\na: 2\n").unwrap_err().line, 2);
        let doc = parse("x: 1\ny: abc\n").unwrap();
        assert_eq!(doc.require("y").unwrap().as_f64().unwrap_err().line, 2);
        assert_eq!(doc.require("z").unwrap_err().line, 1);
        let m = parse("m:\n  rows: 2\n  cols: 2\n  data: [1]\n").unwrap();
        assert_eq!(
            m.require("m").unwrap().as_opencv_matrix().unwrap_err().line,
            4
        );
    }
}
