//! The PLY header: format, elements and their properties.

use super::bytes::{parse_count, scan_header, Scalar};
use super::error::{Pos, Result, ScanError};
use std::path::Path;

/// How the body is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyFormat {
    Ascii,
    BinaryLittleEndian,
    BinaryBigEndian,
}

/// A property: one scalar, or a list with a count type and an item type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PropKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Prop {
    pub name: String,
    pub kind: PropKind,
    /// Header line that declared it.
    pub line: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Element {
    pub name: String,
    pub count: u64,
    pub props: Vec<Prop>,
    pub line: usize,
}

impl Element {
    /// Bytes per row when every property is a scalar; `None` with list properties.
    pub fn fixed_stride(&self) -> Option<usize> {
        self.props.iter().try_fold(0usize, |acc, p| match p.kind {
            PropKind::Scalar(s) => Some(acc + s.size()),
            PropKind::List { .. } => None,
        })
    }

    /// The fewest bytes a binary row can take (a list may be empty).
    pub fn min_stride(&self) -> usize {
        self.props
            .iter()
            .map(|p| match p.kind {
                PropKind::Scalar(s) => s.size(),
                PropKind::List { count, .. } => count.size(),
            })
            .sum()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct PlyHeader {
    pub format: PlyFormat,
    pub elements: Vec<Element>,
    /// Byte offset of the body.
    pub data_start: usize,
    /// Number of header lines (the body starts on the next line).
    pub lines: usize,
}

/// A PLY scalar type name (both the legacy and the sized spellings).
pub fn scalar_type(name: &str) -> Option<Scalar> {
    Some(match name {
        "char" | "int8" => Scalar::I8,
        "uchar" | "uint8" => Scalar::U8,
        "short" | "int16" => Scalar::I16,
        "ushort" | "uint16" => Scalar::U16,
        "int" | "int32" => Scalar::I32,
        "uint" | "uint32" => Scalar::U32,
        "float" | "float32" => Scalar::F32,
        "double" | "float64" => Scalar::F64,
        _ => return None,
    })
}

/// Parses the header at the start of `data`.
pub fn parse_header(path: &Path, data: &[u8]) -> Result<PlyHeader> {
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut lines = 0;
    let bad = |line: usize, msg: String| ScanError::BadHeader {
        path: path.to_path_buf(),
        at: Pos::Line(line),
        msg,
    };
    let data_start = scan_header(path, data, "end_header", |h| {
        lines = h.line;
        let words: Vec<&str> = h.text.split_whitespace().collect();
        if h.line == 1 {
            return match words.as_slice() {
                ["ply"] => Ok(false),
                _ => Err(bad(1, "not a PLY file (first line is not `ply`)".into())),
            };
        }
        match words.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, _version] => {
                format = Some(match *f {
                    "ascii" => PlyFormat::Ascii,
                    "binary_little_endian" => PlyFormat::BinaryLittleEndian,
                    "binary_big_endian" => PlyFormat::BinaryBigEndian,
                    other => return Err(bad(h.line, format!("unknown format {other:?}"))),
                });
            }
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: parse_count(path, h.line, count)?,
                props: Vec::new(),
                line: h.line,
            }),
            ["property", "list", count, item, name] => {
                let count = type_at(path, h.line, count)?;
                let item = type_at(path, h.line, item)?;
                if matches!(count, Scalar::F32 | Scalar::F64) {
                    return Err(bad(h.line, "list count type must be an integer".into()));
                }
                let kind = PropKind::List { count, item };
                push_prop(&mut elements, name, kind, h.line).ok_or_else(|| orphan(path, h.line))?;
            }
            ["property", ty, name] => {
                let kind = PropKind::Scalar(type_at(path, h.line, ty)?);
                push_prop(&mut elements, name, kind, h.line).ok_or_else(|| orphan(path, h.line))?;
            }
            ["end_header"] => return Ok(true),
            _ => return Err(bad(h.line, format!("unexpected line {:?}", h.text))),
        }
        Ok(false)
    })?;
    let format = format.ok_or_else(|| bad(lines, "no `format` line".into()))?;
    Ok(PlyHeader {
        format,
        elements,
        data_start,
        lines,
    })
}

fn type_at(path: &Path, line: usize, name: &str) -> Result<Scalar> {
    scalar_type(name).ok_or_else(|| ScanError::UnknownType {
        path: path.to_path_buf(),
        at: Pos::Line(line),
        ty: name.to_string(),
    })
}

fn push_prop(elements: &mut [Element], name: &str, kind: PropKind, line: usize) -> Option<()> {
    let el = elements.last_mut()?;
    el.props.push(Prop {
        name: name.to_string(),
        kind,
        line,
    });
    Some(())
}

fn orphan(path: &Path, line: usize) -> ScanError {
    ScanError::BadHeader {
        path: path.to_path_buf(),
        at: Pos::Line(line),
        msg: "property before any element".into(),
    }
}
