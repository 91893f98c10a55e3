//! Stage 1a: a scan of the URDF text with `xml-rs` (the parser `urdf-rs` itself runs on, through
//! `serde-xml-rs`) for what `urdf-rs` loses: the root element's name, numbers it parses leniently
//! (`"0.304 0.1O9 0 0"` becomes `(0.304, 0, 0)`), which `<limit>` attributes were written at all, and
//! the line of every `<link>` and `<joint>`.
//!
//! Only the elements `urdf-rs` reads are checked (by their path below `<robot>`); `<gazebo>`,
//! `<transmission>` and other extensions are left alone.

use xml::common::Position;
use xml::reader::{EventReader, ParserConfig, XmlEvent};

use crate::error::SimError;

/// What the text says beyond the parsed `urdf_rs::Robot`.
#[derive(Debug, Default)]
pub(super) struct TextFacts {
    /// The `<link>` children of `<robot>`, in file order (the order of `urdf_rs::Robot::links`).
    pub links: Vec<ElementText>,
    /// The `<joint>` children of `<robot>`, in file order (the order of `urdf_rs::Robot::joints`).
    pub joints: Vec<ElementText>,
}

/// One `<link>` or `<joint>` element.
#[derive(Debug, Default)]
pub(super) struct ElementText {
    /// 1-based line.
    pub line: u64,
    /// For joints: `Some((lower written, upper written))` if it has a `<limit>`.
    pub limit: Option<(bool, bool)>,
}

/// How many numbers an attribute holds.
#[derive(Clone, Copy)]
enum Arity {
    One,
    Vec(usize),
}

/// The numeric attributes `urdf-rs` reads, by element path below `<robot>` (`*` matches one level).
const NUMERIC: &[(&[&str], &[&str], Arity)] = &[
    (&["link", "*", "origin"], &["xyz", "rpy"], Arity::Vec(3)),
    (&["joint", "origin"], &["xyz", "rpy"], Arity::Vec(3)),
    (&["joint", "axis"], &["xyz"], Arity::Vec(3)),
    (&["link", "*", "geometry", "box"], &["size"], Arity::Vec(3)),
    (
        &["link", "*", "geometry", "mesh"],
        &["scale"],
        Arity::Vec(3),
    ),
    (
        &["link", "*", "geometry", "cylinder"],
        &["radius", "length"],
        Arity::One,
    ),
    (
        &["link", "*", "geometry", "capsule"],
        &["radius", "length"],
        Arity::One,
    ),
    (
        &["link", "*", "geometry", "sphere"],
        &["radius"],
        Arity::One,
    ),
    (&["link", "inertial", "mass"], &["value"], Arity::One),
    (
        &["link", "inertial", "inertia"],
        &["ixx", "ixy", "ixz", "iyy", "iyz", "izz"],
        Arity::One,
    ),
    (
        &["joint", "limit"],
        &["lower", "upper", "effort", "velocity"],
        Arity::One,
    ),
];

fn path_matches(pattern: &[&str], path: &[String]) -> bool {
    pattern.len() == path.len() && pattern.iter().zip(path).all(|(p, e)| *p == "*" || p == e)
}

/// Why `value` is not `arity` finite numbers, if it is not.
fn number_problem(value: &str, arity: Arity) -> Option<String> {
    let tokens: Vec<&str> = match arity {
        Arity::One => vec![value.trim()],
        Arity::Vec(_) => value.split_whitespace().collect(),
    };
    for t in &tokens {
        match t.parse::<f64>() {
            Err(_) => return Some(format!("`{t}` is not a number")),
            Ok(x) if !x.is_finite() => return Some(format!("`{t}` is not finite")),
            Ok(_) => {}
        }
    }
    match arity {
        Arity::Vec(n) if tokens.len() != n => Some(format!(
            "expected exactly {n} numbers, found {}",
            tokens.len()
        )),
        _ => None,
    }
}

/// Scan `text`: the root must be `<robot>`, and every numeric attribute `urdf-rs` reads must hold
/// exactly the numbers it should, all finite.
pub(super) fn scan(text: &str, file: &str) -> Result<TextFacts, SimError> {
    let config = ParserConfig::new()
        .ignore_comments(true)
        .coalesce_characters(true);
    let mut reader = EventReader::new_with_config(text.as_bytes(), config);
    let mut facts = TextFacts::default();
    // Element names below <robot>, and the enclosing link/joint for messages.
    let mut path: Vec<String> = Vec::new();
    let mut depth = 0usize;
    let mut owner = String::new();
    loop {
        let event = reader.next().map_err(|e| SimError::UrdfXml {
            file: file.into(),
            message: format!("{e}"),
        })?;
        let line = reader.position().row + 1;
        match event {
            XmlEvent::StartElement {
                name, attributes, ..
            } => {
                let tag = match &name.prefix {
                    Some(p) => format!("{p}:{}", name.local_name),
                    None => name.local_name.clone(),
                };
                let attr = |key: &str| {
                    attributes
                        .iter()
                        .find(|a| a.name.prefix.is_none() && a.name.local_name == key)
                        .map(|a| a.value.as_str())
                };
                if depth == 0 {
                    if tag != "robot" {
                        return Err(SimError::WrongRoot {
                            file: file.into(),
                            found: tag,
                        });
                    }
                } else {
                    path.push(tag.clone());
                }
                depth += 1;
                if path.len() == 1 {
                    let name = attr("name").unwrap_or("");
                    let el = ElementText { line, limit: None };
                    match tag.as_str() {
                        "link" => {
                            owner = format!("link `{name}`");
                            facts.links.push(el);
                        }
                        "joint" => {
                            owner = format!("joint `{name}`");
                            facts.joints.push(el);
                        }
                        _ => owner = format!("<{tag}>"),
                    }
                }
                if path.len() == 2
                    && path[0] == "joint"
                    && tag == "limit"
                    && let Some(j) = facts.joints.last_mut()
                {
                    j.limit = Some((attr("lower").is_some(), attr("upper").is_some()));
                }
                for (pattern, keys, arity) in NUMERIC {
                    if !path_matches(pattern, &path) {
                        continue;
                    }
                    for key in *keys {
                        let Some(value) = attr(key) else { continue };
                        if let Some(reason) = number_problem(value, *arity) {
                            return Err(SimError::BadNumber {
                                file: file.into(),
                                line,
                                element: owner.clone(),
                                attribute: format!("<{tag} {key}=\"{value}\">"),
                                reason,
                            });
                        }
                    }
                }
            }
            XmlEvent::EndElement { .. } => {
                depth = depth.saturating_sub(1);
                path.pop();
            }
            XmlEvent::EndDocument => return Ok(facts),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_checked_token_by_token() {
        let v3 = Arity::Vec(3);
        assert_eq!(number_problem("0 0.1 -2e-3", v3), None);
        assert_eq!(number_problem("  1\t2\n3 ", v3), None);
        assert!(
            number_problem("0.304 0.1O9 0 0", v3)
                .unwrap()
                .contains("`0.1O9`")
        );
        assert!(number_problem("0 0", v3).unwrap().contains("found 2"));
        assert!(number_problem("0 0 0 0", v3).unwrap().contains("found 4"));
        assert!(
            number_problem("0 nan 0", v3)
                .unwrap()
                .contains("not finite")
        );
        assert!(number_problem("", v3).unwrap().contains("found 0"));
        assert_eq!(number_problem(" 0.5 ", Arity::One), None);
        assert!(number_problem("0.5 0.5", Arity::One).is_some());
        assert!(number_problem("inf", Arity::One).is_some());
    }
}
