//! Where in a JSON document deserialization failed, as a field path
//! (`params.points`, `alpha_beta[0]`, `terms[2].weight`): the one reading of
//! serde's errors shared by the service's problems, the jobs' validation and
//! the objective files, so that every "wrong type", "unknown variant" or
//! "unknown field" message names the field a user has to change.
//!
//! Not a validator: range checks live with the types they check, and what a
//! path means to HTTP (400 against 422) is the api module's business.

use serde::de::DeserializeOwned;

/// A serde error and the path of the field it is about (empty: the
/// document itself).
#[derive(Debug)]
pub struct FieldError {
    pub path: String,
    pub error: serde_json::Error,
}

impl FieldError {
    /// The path of `e`, extended by the field's own name for an unknown
    /// field (serde's path stops at the object holding it).
    pub fn of(e: serde_path_to_error::Error<serde_json::Error>) -> FieldError {
        let mut path = e.path().to_string();
        if path == "." {
            path.clear();
        }
        let error = e.into_inner();
        if let Some(rest) = error.to_string().strip_prefix("unknown field `")
            && let Some(name) = rest.split('`').next()
            && path.rsplit('.').next() != Some(name)
        {
            path = join(&path, name);
        }
        FieldError { path, error }
    }

    /// The path, or `root` for the document itself.
    pub fn path_or(&self, root: &str) -> String {
        if self.path.is_empty() {
            root.to_string()
        } else {
            self.path.clone()
        }
    }

    /// The field under `prefix` (`prefix` itself at the root).
    pub fn field(&self, prefix: &str) -> String {
        join(prefix, &self.path)
    }
}

impl std::fmt::Display for FieldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error.fmt(f)
    }
}

/// `prefix.path`, or whichever of the two is not empty.
pub fn join(prefix: &str, path: &str) -> String {
    match (prefix.is_empty(), path.is_empty() || path == ".") {
        (_, true) => prefix.to_string(),
        (true, false) => path.to_string(),
        (false, false) => format!("{prefix}.{path}"),
    }
}

/// `serde_json::from_value`, with the failing field's path.
pub fn from_value<T: DeserializeOwned>(v: serde_json::Value) -> Result<T, FieldError> {
    serde_path_to_error::deserialize(v).map_err(FieldError::of)
}

/// A number as an error message shows it: as Rust's `Display` when it is
/// of an everyday size, in exponent form when very large or very small
/// (`Display` writes 1e300 with 301 digits).
pub fn number(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && a != 0.0 && !(1e-4..1e16).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// `message` without a leading `name: ` for the first of `names` it
/// starts with: library messages lead with their own field (`points: …`),
/// and an error that already names the field would say it twice.
pub fn say_once(names: &[&str], message: impl std::fmt::Display) -> String {
    let message = message.to_string();
    names
        .iter()
        .find_map(|name| message.strip_prefix(&format!("{name}: ")))
        .map_or_else(|| message.clone(), str::to_string)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        points: usize,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        #[serde(default)]
        params: Option<Inner>,
        #[serde(default)]
        pairs: Vec<(f64, f64)>,
    }

    fn path_of(v: serde_json::Value) -> String {
        from_value::<Outer>(v).unwrap_err().path
    }

    #[test]
    fn numbers_are_short_at_any_magnitude() {
        assert_eq!(number(1e300), "1e300");
        assert_eq!(number(-2.5e-9), "-2.5e-9");
        assert_eq!(number(12.5), "12.5");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(f64::NAN), "NaN");
        assert_eq!(number(f64::INFINITY), "inf");
    }

    #[test]
    fn paths_name_the_nested_field_element_or_unknown_name() {
        use serde_json::json;
        assert_eq!(path_of(json!({"params": {"points": -1}})), "params.points");
        assert_eq!(
            path_of(json!({"params": {"points": 1, "bogus": 2}})),
            "params.bogus"
        );
        assert_eq!(path_of(json!({"bogus": 2})), "bogus");
        assert_eq!(
            path_of(json!({"pairs": [[1.0, 2.0], [1.0, "x"]]})),
            "pairs[1][1]"
        );
        assert_eq!(path_of(json!("text")), "");
        let e = from_value::<Outer>(json!({"params": {"points": "x"}})).unwrap_err();
        assert_eq!(e.field("body"), "body.params.points");
        assert!(e.to_string().contains("expected usize"), "{e}");
        assert_eq!(e.path_or("body"), "params.points");
        assert_eq!(
            from_value::<Outer>(json!("text"))
                .unwrap_err()
                .path_or("body"),
            "body"
        );
        assert_eq!(join("", ""), "");
        assert_eq!(join("params", ""), "params");
    }
}
