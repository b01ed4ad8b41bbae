//! A minimal well-formedness check for the SVG this module writes: balanced tags, quoted
//! attributes, and finite numbers in every coordinate attribute. Used by the tests (ours and the
//! report's) to prove a plot parses; not a general XML parser.

/// What [`check_well_formed`] found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SvgSummary {
    /// Elements seen, by tag name, in document order.
    pub elements: Vec<String>,
    /// Text content of the `<text>` elements, unescaped only for the five XML entities.
    pub texts: Vec<String>,
    /// Number of points over all `polyline` elements.
    pub polyline_points: usize,
}

/// Attributes that must hold finite numbers.
const NUMERIC: &[&str] = &[
    "x", "y", "x1", "y1", "x2", "y2", "cx", "cy", "r", "width", "height",
];

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
}

fn finite(v: &str) -> bool {
    v.parse::<f64>().is_ok_and(f64::is_finite)
}

/// Parses `svg` far enough to prove it well formed.
///
/// # Errors
/// The first problem, naming the byte offset.
pub fn check_well_formed(svg: &str) -> Result<SvgSummary, String> {
    let mut out = SvgSummary::default();
    let mut stack: Vec<(String, usize)> = Vec::new();
    let mut i = 0usize;
    let b = svg.as_bytes();
    let mut text_start: Option<usize> = None;
    while i < b.len() {
        if b[i] != b'<' {
            if b[i] == b'>' {
                return Err(format!("stray '>' at byte {i}"));
            }
            i += 1;
            continue;
        }
        let end = svg[i..]
            .find('>')
            .map(|e| i + e)
            .ok_or_else(|| format!("unterminated tag at byte {i}"))?;
        let inner = &svg[i + 1..end];
        if let Some(name) = inner.strip_prefix('/') {
            let name = name.trim();
            let (open, _) = stack
                .pop()
                .ok_or_else(|| format!("closing </{name}> without an open tag at byte {i}"))?;
            if open != name {
                return Err(format!("</{name}> at byte {i} closes <{open}>"));
            }
            if name == "text" {
                if let Some(s) = text_start.take() {
                    out.texts.push(unescape(&svg[s..i]));
                }
            }
        } else {
            let self_closing = inner.ends_with('/');
            let body = inner.trim_end_matches('/');
            let name_end = body.find(char::is_whitespace).unwrap_or(body.len());
            let name = &body[..name_end];
            if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(format!("bad tag name '{name}' at byte {i}"));
            }
            check_attributes(&body[name_end..], i, &mut out)?;
            out.elements.push(name.to_string());
            if !self_closing {
                stack.push((name.to_string(), i));
                if name == "text" {
                    text_start = Some(end + 1);
                }
            }
        }
        i = end + 1;
    }
    if let Some((name, at)) = stack.pop() {
        return Err(format!("<{name}> at byte {at} is never closed"));
    }
    if out.elements.first().map(String::as_str) != Some("svg") {
        return Err("the document does not start with <svg>".to_string());
    }
    Ok(out)
}

fn check_attributes(mut rest: &str, at: usize, out: &mut SvgSummary) -> Result<(), String> {
    loop {
        rest = rest.trim_start();
        if rest.is_empty() {
            return Ok(());
        }
        let eq = rest
            .find('=')
            .ok_or_else(|| format!("attribute without '=' in the tag at byte {at}"))?;
        let key = rest[..eq].trim();
        let after = &rest[eq + 1..];
        let quote = after
            .chars()
            .next()
            .filter(|c| *c == '"' || *c == '\'')
            .ok_or_else(|| format!("unquoted attribute {key} in the tag at byte {at}"))?;
        let close = after[1..]
            .find(quote)
            .ok_or_else(|| format!("unterminated attribute {key} in the tag at byte {at}"))?;
        let value = &after[1..1 + close];
        if value.contains('<') {
            return Err(format!(
                "'<' inside attribute {key} in the tag at byte {at}"
            ));
        }
        if NUMERIC.contains(&key) && !finite(value) {
            return Err(format!(
                "attribute {key}=\"{value}\" is not a finite number (tag at byte {at})"
            ));
        }
        if key == "points" {
            for pair in value.split_whitespace() {
                let (x, y) = pair
                    .split_once(',')
                    .ok_or_else(|| format!("bad point '{pair}' (tag at byte {at})"))?;
                if !(finite(x) && finite(y)) {
                    return Err(format!("non-finite point '{pair}' (tag at byte {at})"));
                }
                out.polyline_points += 1;
            }
        }
        rest = &after[2 + close..];
    }
}
