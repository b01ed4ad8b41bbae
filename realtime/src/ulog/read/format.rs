//! ULog message formats (`F` messages): `name:type field;type[n] field;...`, and the byte layout
//! of the fields a reader asks for, nested types included.

use std::collections::HashMap;

/// One field of a format: its type name, array length (1 for scalars) and field name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldDef {
    /// Type name: a basic type (`float`, `uint64_t`, ...) or another format's name.
    pub type_name: String,
    /// Array length, 1 for a scalar.
    pub array_len: usize,
    /// Field name.
    pub name: String,
}

/// Parses a format message payload into its name and fields.
///
/// # Errors
/// A message naming what is malformed (the caller adds the byte offset).
pub fn parse_format(payload: &[u8]) -> Result<(String, Vec<FieldDef>), String> {
    let text = std::str::from_utf8(payload).map_err(|_| "format is not UTF-8".to_string())?;
    let (name, rest) = text
        .split_once(':')
        .ok_or_else(|| "format has no ':' after the message name".to_string())?;
    if name.is_empty() {
        return Err("format has an empty message name".to_string());
    }
    let mut fields = Vec::new();
    for part in rest.split(';').filter(|p| !p.is_empty()) {
        let (ty, field_name) = part
            .trim()
            .split_once(' ')
            .ok_or_else(|| format!("format {name}: field '{part}' has no type"))?;
        let (type_name, array_len) = match ty.split_once('[') {
            Some((t, n)) => {
                let n = n
                    .strip_suffix(']')
                    .and_then(|n| n.parse::<usize>().ok())
                    .ok_or_else(|| format!("format {name}: bad array length in '{ty}'"))?;
                (t, n)
            }
            None => (ty, 1),
        };
        fields.push(FieldDef {
            type_name: type_name.to_string(),
            array_len,
            name: field_name.to_string(),
        });
    }
    Ok((name.to_string(), fields))
}

/// Size in bytes of a basic ULog type, `None` for a nested (user) type.
pub fn basic_size(type_name: &str) -> Option<usize> {
    Some(match type_name {
        "int8_t" | "uint8_t" | "bool" | "char" => 1,
        "int16_t" | "uint16_t" => 2,
        "int32_t" | "uint32_t" | "float" => 4,
        "int64_t" | "uint64_t" | "double" => 8,
        _ => return None,
    })
}

/// Deepest nesting of formats accepted (PX4 nests two levels at most); guards against cycles.
const MAX_NESTING: usize = 8;

/// The formats of one log, keyed by message name.
#[derive(Debug, Default)]
pub struct Formats {
    defs: HashMap<String, Vec<FieldDef>>,
}

/// Where a top-level scalar field lives inside a data payload (after the 2-byte msg_id).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldSlot {
    /// Byte offset from the start of the data (msg_id excluded).
    pub offset: usize,
    /// Basic type of the field.
    pub kind: BasicKind,
    /// Array length (1 for scalars).
    pub array_len: usize,
}

/// The basic types a slot can hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum BasicKind {
    I8,
    U8,
    Bool,
    I16,
    U16,
    I32,
    U32,
    F32,
    I64,
    U64,
    F64,
}

impl BasicKind {
    fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "int8_t" => Self::I8,
            "uint8_t" | "char" => Self::U8,
            "bool" => Self::Bool,
            "int16_t" => Self::I16,
            "uint16_t" => Self::U16,
            "int32_t" => Self::I32,
            "uint32_t" => Self::U32,
            "float" => Self::F32,
            "int64_t" => Self::I64,
            "uint64_t" => Self::U64,
            "double" => Self::F64,
            _ => return None,
        })
    }

    /// Size of one element, bytes.
    pub fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 | Self::Bool => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }
}

impl FieldSlot {
    /// Reads element `index` as f64, `None` when the payload is too short or the index is out of
    /// the array.
    pub fn read_f64(&self, data: &[u8], index: usize) -> Option<f64> {
        if index >= self.array_len {
            return None;
        }
        let size = self.kind.size();
        let at = self.offset.checked_add(index.checked_mul(size)?)?;
        let b = data.get(at..at.checked_add(size)?)?;
        let mut a = [0u8; 8];
        a[..size].copy_from_slice(b);
        Some(match self.kind {
            BasicKind::I8 => f64::from(b[0] as i8),
            BasicKind::U8 => f64::from(b[0]),
            BasicKind::Bool => f64::from(u8::from(b[0] != 0)),
            BasicKind::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            BasicKind::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            BasicKind::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            BasicKind::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            BasicKind::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            BasicKind::I64 => i64::from_le_bytes(a) as f64,
            BasicKind::U64 => u64::from_le_bytes(a) as f64,
            BasicKind::F64 => f64::from_le_bytes(a),
        })
    }

    /// Reads element 0 as u64 (for timestamps), `None` when out of bounds or not an integer.
    pub fn read_u64(&self, data: &[u8]) -> Option<u64> {
        let size = self.kind.size();
        let b = data.get(self.offset..self.offset.checked_add(size)?)?;
        let mut a = [0u8; 8];
        a[..size].copy_from_slice(b);
        match self.kind {
            BasicKind::U64 | BasicKind::U32 | BasicKind::U16 | BasicKind::U8 => {
                Some(u64::from_le_bytes(a))
            }
            _ => None,
        }
    }
}

impl Formats {
    /// Adds (or replaces) a format definition.
    pub fn insert(&mut self, name: String, fields: Vec<FieldDef>) {
        self.defs.insert(name, fields);
    }

    /// Whether a format of this name has been defined.
    pub fn contains(&self, name: &str) -> bool {
        self.defs.contains_key(name)
    }

    /// Size in bytes of one instance of the named type (basic or nested).
    pub fn type_size(&self, type_name: &str, depth: usize) -> Result<usize, String> {
        if let Some(s) = basic_size(type_name) {
            return Ok(s);
        }
        if depth > MAX_NESTING {
            return Err(format!(
                "format {type_name} nests deeper than {MAX_NESTING}"
            ));
        }
        let fields = self
            .defs
            .get(type_name)
            .ok_or_else(|| format!("no format definition for type {type_name}"))?;
        let mut total = 0usize;
        for f in fields {
            let one = self.type_size(&f.type_name, depth + 1)?;
            total = total
                .checked_add(
                    one.checked_mul(f.array_len)
                        .ok_or("format size overflows")?,
                )
                .ok_or("format size overflows")?;
        }
        Ok(total)
    }

    /// The slot of each top-level basic field of `message`, keyed by field name.
    ///
    /// # Errors
    /// When the format or a nested type is missing or recursive.
    pub fn slots(&self, message: &str) -> Result<HashMap<String, FieldSlot>, String> {
        let fields = self
            .defs
            .get(message)
            .ok_or_else(|| format!("no format definition for {message}"))?;
        let mut out = HashMap::new();
        let mut offset = 0usize;
        for f in fields {
            let one = self.type_size(&f.type_name, 1)?;
            if let Some(kind) = BasicKind::from_name(&f.type_name) {
                out.insert(
                    f.name.clone(),
                    FieldSlot {
                        offset,
                        kind,
                        array_len: f.array_len,
                    },
                );
            }
            offset = offset
                .checked_add(
                    one.checked_mul(f.array_len)
                        .ok_or("format size overflows")?,
                )
                .ok_or("format size overflows")?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_fields_arrays_and_nested_sizes() {
        let (name, fields) =
            parse_format(b"vehicle_attitude:uint64_t timestamp;float[4] q;uint8_t[4] _padding0;")
                .unwrap();
        assert_eq!(name, "vehicle_attitude");
        assert_eq!(fields.len(), 3);
        assert_eq!(fields[1].array_len, 4);
        let mut f = Formats::default();
        f.insert(name, fields);
        let (n2, f2) =
            parse_format(b"outer:uint64_t timestamp;vehicle_attitude[2] a;bool b;").unwrap();
        f.insert(n2, f2);
        assert_eq!(f.type_size("vehicle_attitude", 0).unwrap(), 8 + 16 + 4);
        let slots = f.slots("outer").unwrap();
        assert_eq!(slots["b"].offset, 8 + 2 * 28);
        assert!(!slots.contains_key("a"));
        let q = f.slots("vehicle_attitude").unwrap()["q"];
        let mut data = vec![0u8; 28];
        data[12..16].copy_from_slice(&0.5f32.to_le_bytes());
        assert_eq!(q.read_f64(&data, 1), Some(0.5));
        assert_eq!(q.read_f64(&data, 4), None);
        assert_eq!(q.read_f64(&data[..13], 1), None);
    }

    #[test]
    fn rejects_malformed_formats_and_cycles() {
        assert!(parse_format(b"no_colon").is_err());
        assert!(parse_format(b"m:float[x] a;").is_err());
        assert!(parse_format(b"m:floatonly;").is_err());
        let mut f = Formats::default();
        let (n, fl) = parse_format(b"a:a self;").unwrap();
        f.insert(n, fl);
        assert!(f.type_size("a", 0).is_err());
        assert!(f.slots("missing").is_err());
    }
}
