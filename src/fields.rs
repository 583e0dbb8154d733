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

/// The rule a JSON number past f64 (`1e400`) broke, as a problem's
/// `limit`: one wording for plans and jobs.
pub const FINITE_DOUBLE: &str = "a finite IEEE-754 double";

/// `prefix.path`, or whichever of the two is not empty.
pub fn join(prefix: &str, path: &str) -> String {
    match (prefix.is_empty(), path.is_empty() || path == ".") {
        (_, true) => prefix.to_string(),
        (true, false) => path.to_string(),
        (false, false) => format!("{prefix}.{path}"),
    }
}

/// `serde_json::from_value`, with the failing field's path, and strict
/// about objects: where a struct is expected only a JSON object is taken
/// (serde's derive also reads a struct from an array of its fields in
/// order, so `"params": [300, "dither"]` was a valid plan).
///
/// Where a name from a fixed set (an enum such as `planner`) got a value
/// of another type, serde says only "expected string or map"; the error
/// then lists the names, found by reading the document once more with an
/// empty name in that place.
pub fn from_value<T: DeserializeOwned>(v: serde_json::Value) -> Result<T, FieldError> {
    let e = match strict::<T>(&v) {
        Ok(t) => return Ok(t),
        Err(e) => e,
    };
    Err(naming_variants::<T>(e, v))
}

fn strict<T: DeserializeOwned>(v: &serde_json::Value) -> Result<T, FieldError> {
    serde_path_to_error::deserialize(Strict(v)).map_err(FieldError::of)
}

/// A `serde_json::Value` read as `&Value` reads itself, except that a
/// struct must be an object; the strictness carries into every nested
/// value. (Untagged and internally tagged enums buffer their input and
/// read it back with serde's own, lenient deserializer.)
struct Strict<'a>(&'a serde_json::Value);

type JsonError = serde_json::Error;

impl<'de> serde::Deserializer<'de> for Strict<'de> {
    type Error = JsonError;

    fn deserialize_any<V: serde::de::Visitor<'de>>(self, v: V) -> Result<V::Value, JsonError> {
        use serde_json::Value;
        match self.0 {
            Value::Object(m) => v.visit_map(StrictMap {
                iter: m.iter(),
                value: None,
            }),
            Value::Array(a) => {
                let mut seq = StrictSeq { iter: a.iter() };
                let out = v.visit_seq(&mut seq)?;
                // A tuple or fixed array stops reading at its length; the
                // rest of a longer array must not be dropped unseen
                // (serde_json's own reader refuses it the same way).
                let used = a.len() - seq.iter.len();
                if used == a.len() {
                    Ok(out)
                } else {
                    let expected = format!("an array of length {used}");
                    Err(serde::de::Error::invalid_length(
                        a.len(),
                        &expected.as_str(),
                    ))
                }
            }
            other => other.deserialize_any(v),
        }
    }

    fn deserialize_struct<V: serde::de::Visitor<'de>>(
        self,
        _name: &'static str,
        _fields: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, JsonError> {
        match self.0 {
            serde_json::Value::Object(_) => self.deserialize_any(v),
            other => Err(serde::de::Error::invalid_type(
                unexpected(other),
                &"a JSON object",
            )),
        }
    }

    fn deserialize_option<V: serde::de::Visitor<'de>>(self, v: V) -> Result<V::Value, JsonError> {
        match self.0 {
            serde_json::Value::Null => v.visit_none(),
            _ => v.visit_some(self),
        }
    }

    fn deserialize_newtype_struct<V: serde::de::Visitor<'de>>(
        self,
        _name: &'static str,
        v: V,
    ) -> Result<V::Value, JsonError> {
        v.visit_newtype_struct(self)
    }

    fn deserialize_enum<V: serde::de::Visitor<'de>>(
        self,
        name: &'static str,
        variants: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, JsonError> {
        // An externally tagged variant's content is read strictly too
        // (`{"cube": [0.1, 2.0]}` was a cube of side 0.1 and mass 2).
        match self.0 {
            serde_json::Value::Object(m) if m.len() == 1 => {
                let (variant, value) = m.iter().next().expect("one entry");
                v.visit_enum(StrictEnum { variant, value })
            }
            other => other.deserialize_enum(name, variants, v),
        }
    }

    fn deserialize_ignored_any<V: serde::de::Visitor<'de>>(
        self,
        v: V,
    ) -> Result<V::Value, JsonError> {
        v.visit_unit()
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string
        bytes byte_buf unit unit_struct seq tuple tuple_struct map identifier
    }
}

/// One `{"variant": content}` entry, its content read by [`Strict`].
struct StrictEnum<'a> {
    variant: &'a str,
    value: &'a serde_json::Value,
}

impl<'de> serde::de::EnumAccess<'de> for StrictEnum<'de> {
    type Error = JsonError;
    type Variant = Strict<'de>;

    fn variant_seed<S: serde::de::DeserializeSeed<'de>>(
        self,
        seed: S,
    ) -> Result<(S::Value, Strict<'de>), JsonError> {
        let key = seed.deserialize(serde::de::value::BorrowedStrDeserializer::new(self.variant))?;
        Ok((key, Strict(self.value)))
    }
}

impl<'de> serde::de::VariantAccess<'de> for Strict<'de> {
    type Error = JsonError;

    fn unit_variant(self) -> Result<(), JsonError> {
        match self.0 {
            serde_json::Value::Null => Ok(()),
            other => Err(serde::de::Error::invalid_type(
                unexpected(other),
                &"unit variant",
            )),
        }
    }

    fn newtype_variant_seed<T: serde::de::DeserializeSeed<'de>>(
        self,
        seed: T,
    ) -> Result<T::Value, JsonError> {
        seed.deserialize(self)
    }

    fn tuple_variant<V: serde::de::Visitor<'de>>(
        self,
        _len: usize,
        v: V,
    ) -> Result<V::Value, JsonError> {
        serde::Deserializer::deserialize_any(self, v)
    }

    fn struct_variant<V: serde::de::Visitor<'de>>(
        self,
        fields: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, JsonError> {
        serde::Deserializer::deserialize_struct(self, "", fields, v)
    }
}

fn unexpected(v: &serde_json::Value) -> serde::de::Unexpected<'_> {
    use serde::de::Unexpected;
    use serde_json::Value;
    match v {
        Value::Null => Unexpected::Unit,
        Value::Bool(b) => Unexpected::Bool(*b),
        Value::Number(n) => n
            .as_f64()
            .map_or(Unexpected::Other("number"), Unexpected::Float),
        Value::String(s) => Unexpected::Str(s),
        Value::Array(_) => Unexpected::Seq,
        Value::Object(_) => Unexpected::Map,
    }
}

struct StrictMap<'a> {
    iter: serde_json::map::Iter<'a>,
    value: Option<&'a serde_json::Value>,
}

impl<'de> serde::de::MapAccess<'de> for StrictMap<'de> {
    type Error = JsonError;

    fn next_key_seed<K: serde::de::DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, JsonError> {
        match self.iter.next() {
            Some((k, v)) => {
                self.value = Some(v);
                seed.deserialize(serde::de::value::BorrowedStrDeserializer::new(k))
                    .map(Some)
            }
            None => Ok(None),
        }
    }

    fn next_value_seed<S: serde::de::DeserializeSeed<'de>>(
        &mut self,
        seed: S,
    ) -> Result<S::Value, JsonError> {
        let v = self
            .value
            .take()
            .ok_or_else(|| serde::de::Error::custom("a value was read before its key"))?;
        seed.deserialize(Strict(v))
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.iter.len())
    }
}

struct StrictSeq<'a> {
    iter: std::slice::Iter<'a, serde_json::Value>,
}

impl<'de> serde::de::SeqAccess<'de> for StrictSeq<'de> {
    type Error = JsonError;

    fn next_element_seed<S: serde::de::DeserializeSeed<'de>>(
        &mut self,
        seed: S,
    ) -> Result<Option<S::Value>, JsonError> {
        self.iter
            .next()
            .map(|v| seed.deserialize(Strict(v)))
            .transpose()
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.iter.len())
    }
}

/// The range in an "X is outside RANGE" message of the library's
/// validators (`0 is outside 1..=16; …` → `1..=16`), as a problem's
/// `limit`.
pub fn range_in(message: &str) -> Option<String> {
    let (_, rest) = message.split_once(" is outside ")?;
    // An interval may hold spaces (`[0, 1]`, `(0, 1e6]`): it ends at its
    // closing bracket; a Rust range (`1..=16`) at the first space or `;`.
    let range = if rest.starts_with(['[', '(']) {
        let end = rest.find([']', ')'])?;
        &rest[..=end]
    } else {
        rest.split([';', ' ']).next().unwrap_or(rest)
    };
    (!range.is_empty()).then(|| range.to_string())
}

/// What a serde error says was expected (`invalid type: string "x",
/// expected u32` → `u32`; `invalid length 3, expected an array of length
/// 2` → `an array of length 2`), as the `limit` of a problem: the rule the
/// value broke. None for errors that name no expectation.
pub fn expected_in(message: &str) -> Option<String> {
    let (_, rest) = message.split_once(", expected ")?;
    let rest = rest.split(" at line ").next().unwrap_or(rest).trim();
    if rest.is_empty() {
        return None;
    }
    // serde names targets by their Rust type; a client is told what to
    // send instead. Not the type's range (`0..=4294967295` for a u32):
    // the field's own, checked after this, is narrower, and a limit must
    // not promise what the next check refuses.
    let told = match rest {
        "usize" | "u64" | "u32" | "u16" | "u8" => "a whole number >= 0",
        "isize" | "i64" | "i32" => "a whole number",
        "f64" | "f32" => "a number",
        other if other.starts_with("struct ") => "an object",
        other => other,
    };
    Some(told.to_string())
}

/// The value at `path` (as [`FieldError::path`] writes it: `a.b[2].c`)
/// inside `v`, for rewriting it.
fn value_at_mut<'a>(v: &'a mut serde_json::Value, path: &str) -> Option<&'a mut serde_json::Value> {
    let mut at = v;
    for part in path.split('.').filter(|p| !p.is_empty()) {
        let (key, mut rest) = part.split_once('[').map_or((part, ""), |(k, r)| (k, r));
        if !key.is_empty() {
            at = at.get_mut(key)?;
        }
        while !rest.is_empty() {
            let (index, after) = rest.split_once(']')?;
            at = at.get_mut(index.parse::<usize>().ok()?)?;
            rest = after.strip_prefix('[').unwrap_or(after);
        }
    }
    Some(at)
}

fn naming_variants<T: DeserializeOwned>(e: FieldError, mut v: serde_json::Value) -> FieldError {
    let msg = e.error.to_string();
    let Some(got) = msg
        .strip_prefix("invalid type: ")
        .or_else(|| msg.strip_prefix("invalid value: "))
        .and_then(|r| {
            r.strip_suffix(", expected string or map")
                .or_else(|| r.strip_suffix(", expected map with a single key"))
        })
    else {
        return e;
    };
    let Some(slot) = value_at_mut(&mut v, &e.path) else {
        return e;
    };
    *slot = serde_json::Value::String(String::new());
    let names = match strict::<T>(&v) {
        Err(p) if p.path == e.path => p
            .error
            .to_string()
            .split_once(", expected ")
            .map(|(_, names)| names.to_string()),
        _ => None,
    };
    match names {
        Some(names) => FieldError {
            error: serde::de::Error::custom(format_args!("invalid type: {got}, expected {names}")),
            path: e.path,
        },
        None => e,
    }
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

/// The path (`params.points`, `terms[2].weight`) of the first key given
/// twice within one object of the JSON document `bytes`, if any.
/// `serde_json::Value` keeps the last of them without a word, so a
/// document read through it can mean something else than its sender
/// thought; typed readers refuse them (`duplicate field`), and readers of
/// `Value`s call this first to do the same.
pub fn first_duplicate_key(bytes: &[u8]) -> Result<Option<String>, serde_json::Error> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let dup = serde::de::DeserializeSeed::deserialize(DuplicateKeys(String::new()), &mut de)?;
    de.end()?;
    Ok(dup)
}

/// The message for a key given twice at `path` (`params.points` →
/// "duplicate field `points`", as serde's typed readers say it).
pub fn duplicate_key_message(path: &str) -> String {
    let key = path.rsplit('.').next().unwrap_or(path);
    format!("duplicate field `{key}`")
}

/// `message` without the leading `name: ` labels that only repeat the
/// components of `path` (`params.limits.max_stitch_mm` and `limits:
/// max_stitch_mm: 0.1 is outside …` → `0.1 is outside …`): a library
/// error names its own field, nested, and the problem names the path.
pub fn without_path_labels(path: &str, message: &str) -> String {
    let parts: Vec<&str> = path
        .split(['.', '['])
        .map(|p| p.trim_end_matches(']'))
        .filter(|p| !p.is_empty())
        .collect();
    let mut rest = message;
    while let Some(next) = parts
        .iter()
        .find_map(|p| rest.strip_prefix(p).and_then(|r| r.strip_prefix(": ")))
    {
        rest = next;
    }
    rest.to_string()
}

/// Walks a JSON value and finds the path of the first key repeated
/// within one object.
struct DuplicateKeys(String);

impl<'de> serde::de::DeserializeSeed<'de> for DuplicateKeys {
    type Value = Option<String>;
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> serde::de::Visitor<'de> for DuplicateKeys {
    type Value = Option<String>;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, _: bool) -> Result<Self::Value, E> {
        Ok(None)
    }
    fn visit_i64<E>(self, _: i64) -> Result<Self::Value, E> {
        Ok(None)
    }
    fn visit_u64<E>(self, _: u64) -> Result<Self::Value, E> {
        Ok(None)
    }
    fn visit_f64<E>(self, _: f64) -> Result<Self::Value, E> {
        Ok(None)
    }
    fn visit_str<E>(self, _: &str) -> Result<Self::Value, E> {
        Ok(None)
    }
    fn visit_unit<E>(self) -> Result<Self::Value, E> {
        Ok(None)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut first = None;
        let mut i = 0;
        while let Some(dup) = seq.next_element_seed(DuplicateKeys(format!("{}[{i}]", self.0)))? {
            first = first.or(dup);
            i += 1;
        }
        Ok(first)
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let mut first = None;
        let mut seen = std::collections::HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            let path = if self.0.is_empty() {
                key.clone()
            } else {
                format!("{}.{key}", self.0)
            };
            if !seen.insert(key) && first.is_none() {
                first = Some(path.clone());
            }
            let inner = map.next_value_seed(DuplicateKeys(path))?;
            first = first.or(inner);
        }
        Ok(first)
    }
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

    #[test]
    fn limits_read_from_messages_keep_whole_intervals_and_name_no_rust_types() {
        assert_eq!(
            range_in("0 is outside 1..=16; lower it").as_deref(),
            Some("1..=16")
        );
        // The interval's own space does not cut it in half.
        assert_eq!(
            range_in("-1 is outside [0, 1]; raise it").as_deref(),
            Some("[0, 1]")
        );
        assert_eq!(
            range_in("2e6 is outside (0, 1e6] mm").as_deref(),
            Some("(0, 1e6]")
        );
        assert_eq!(range_in("no range here"), None);
        let e = |m: &str| expected_in(m);
        assert_eq!(
            e("invalid type: floating point `1e10`, expected u32 at line 1 column 9").as_deref(),
            Some("a whole number >= 0")
        );
        assert_eq!(
            e("invalid type: null, expected struct PlanParams").as_deref(),
            Some("an object")
        );
        assert_eq!(
            e("invalid length 3, expected an array of length 2").as_deref(),
            Some("an array of length 2")
        );
    }

    fn path_of(v: serde_json::Value) -> String {
        from_value::<Outer>(v).unwrap_err().path
    }

    #[derive(Debug, Deserialize)]
    #[serde(rename_all = "lowercase")]
    #[allow(dead_code)]
    enum Pick {
        Tree,
        Tsp,
        Other,
    }

    #[derive(Debug, Deserialize)]
    #[allow(dead_code)]
    struct Picks {
        picks: Vec<Option<Pick>>,
    }

    #[test]
    fn a_name_of_the_wrong_type_lists_the_names_at_its_path() {
        use serde_json::json;
        for (bad, got) in [
            (json!(5), "integer `5`"),
            (json!([]), "sequence"),
            (json!({}), "map"),
        ] {
            let e = from_value::<Picks>(json!({"picks": ["tree", bad]})).unwrap_err();
            assert_eq!(e.path, "picks[1]");
            assert_eq!(
                e.error.to_string(),
                format!("invalid type: {got}, expected one of `tree`, `tsp`, `other`")
            );
        }
        // An externally tagged variant's content is read strictly.
        #[derive(Debug, Deserialize)]
        #[serde(rename_all = "lowercase", deny_unknown_fields)]
        #[allow(dead_code)]
        enum Body {
            Cube { side: f64, mass: f64 },
            Sphere(Inner),
            Plain,
        }
        assert!(from_value::<Body>(json!({"cube": {"side": 0.1, "mass": 2.0}})).is_ok());
        assert!(from_value::<Body>(json!({"sphere": {"points": 3}})).is_ok());
        assert!(from_value::<Body>(json!("plain")).is_ok());
        for bad in [json!({"cube": [0.1, 2.0]}), json!({"sphere": [3]})] {
            let e = from_value::<Body>(bad.clone()).unwrap_err();
            assert!(e.error.to_string().contains("a JSON object"), "{bad}: {e}");
        }
        // A wrong name keeps serde's own message.
        let e = from_value::<Picks>(json!({"picks": ["tsp", "nope"]})).unwrap_err();
        assert!(
            e.error.to_string().starts_with("unknown variant `nope`"),
            "{e}"
        );
        assert_eq!(
            value_at_mut(&mut json!({"a": [{"b": [0, 7]}]}), "a[0].b[1]").cloned(),
            Some(json!(7))
        );
    }

    #[test]
    fn duplicate_keys_are_found_at_any_depth_with_their_path() {
        let dup = |s: &str| first_duplicate_key(s.as_bytes()).unwrap();
        assert_eq!(dup(r#"{"a": 1, "b": {"c": [1, {"d": 2}]}}"#), None);
        assert_eq!(
            dup(r#"{"kind": "plan", "kind": "x"}"#).as_deref(),
            Some("kind")
        );
        assert_eq!(
            dup(r#"{"params": {"points": 3, "seed": 1, "points": 5}}"#).as_deref(),
            Some("params.points")
        );
        assert_eq!(
            dup(r#"{"terms": [{"w": 1}, {"w": 1, "w": 2}]}"#).as_deref(),
            Some("terms[1].w")
        );
        // The same key in two objects is no duplicate.
        assert_eq!(dup(r#"[{"w": 1}, {"w": 2}]"#), None);
        assert!(first_duplicate_key(b"{\"a\": ").is_err());
    }

    #[test]
    fn structs_are_objects_only_at_any_depth() {
        use serde_json::json;
        // serde's derive alone reads both of these (fields in order).
        let e = from_value::<Outer>(json!([null, []])).unwrap_err();
        assert_eq!(e.path, "");
        assert!(e.to_string().contains("a JSON object"), "{e}");
        let e = from_value::<Outer>(json!({"params": [300]})).unwrap_err();
        assert_eq!(e.path, "params");
        assert!(e.to_string().contains("invalid type: sequence"), "{e}");
        // Arrays stay arrays, options stay optional, objects read as before.
        let o = from_value::<Outer>(json!({"params": {"points": 3}, "pairs": [[1, 2.5]]})).unwrap();
        assert_eq!(o.params.map(|p| p.points), Some(3));
        assert_eq!(o.pairs, vec![(1.0, 2.5)]);
        assert!(
            from_value::<Outer>(json!({"params": null}))
                .unwrap()
                .params
                .is_none()
        );
        assert_eq!(
            from_value::<std::collections::BTreeMap<String, u8>>(json!({"a": 1})).unwrap()["a"],
            1
        );
    }

    #[test]
    fn tuples_and_arrays_refuse_extra_elements_with_their_path() {
        use serde_json::json;
        // serde_json's own reader refuses these; a lenient one would read
        // (1, 2) and drop the rest unseen.
        let e = from_value::<Outer>(json!({"pairs": [[1, 2], [1, 2, "junk", {}]]})).unwrap_err();
        assert_eq!(e.path, "pairs[1]");
        assert!(e.to_string().contains("invalid length 4"), "{e}");
        assert_eq!(
            expected_in(&e.to_string()).as_deref(),
            Some("an array of length 2")
        );
        assert!(serde_json::from_value::<Vec<(f64, f64)>>(json!([[1, 2, 3]])).is_err());
        let e = from_value::<[f64; 2]>(json!([0.5, 0.5, 9])).unwrap_err();
        assert!(e.to_string().contains("invalid length 3"), "{e}");
        // Exactly as long, and growable sequences of any length, still read.
        assert_eq!(from_value::<[f64; 2]>(json!([0.5, 1])).unwrap(), [0.5, 1.0]);
        assert_eq!(from_value::<Vec<u8>>(json!([1, 2, 3, 4])).unwrap().len(), 4);
    }

    #[test]
    fn path_labels_are_said_once() {
        assert_eq!(
            without_path_labels(
                "params.limits.max_stitch_mm",
                "limits: max_stitch_mm: 0.1 is outside [0.5, 12.7]"
            ),
            "0.1 is outside [0.5, 12.7]"
        );
        // Labels of other fields, and text that only starts like one, stay.
        assert_eq!(
            without_path_labels("params.points", "radius_mm: too small"),
            "radius_mm: too small"
        );
        assert_eq!(
            without_path_labels("alpha_beta[0]", "alpha_beta[0] needs two numbers"),
            "alpha_beta[0] needs two numbers"
        );
    }

    #[test]
    fn the_expectation_of_a_serde_error_is_its_limit() {
        let e = serde_json::from_str::<u32>("\"x\"")
            .unwrap_err()
            .to_string();
        assert_eq!(
            expected_in(&e).as_deref(),
            Some("a whole number >= 0"),
            "{e}"
        );
        let e = serde_json::from_str::<usize>("-1").unwrap_err().to_string();
        assert_eq!(
            expected_in(&e).as_deref(),
            Some("a whole number >= 0"),
            "{e}"
        );
        let e = serde_json::from_str::<f64>("\"x\"")
            .unwrap_err()
            .to_string();
        assert_eq!(expected_in(&e).as_deref(), Some("a number"), "{e}");
        let e = serde_json::from_str::<[u8; 2]>("[1]")
            .unwrap_err()
            .to_string();
        assert_eq!(
            expected_in(&e).as_deref(),
            Some("an array of length 2"),
            "{e}"
        );
        assert_eq!(expected_in("points: 0 is outside 1..=10"), None);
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
