//! The `[[law]]` table as written: one flat table of fields (`predictor = "oscillation"`,
//! `period_s = 2`), read into the typed [`LawSpec`] and written back.
//!
//! Reading is two steps. First a syntactic one: each field is put under the part of the law
//! it belongs to — the pose source's fields under `source`, the predictor's under
//! `predictor`, the excitation under `feedforward`, the smoothing limits under `smoothing`,
//! κ̂/Δt̂/the sensor under `sensing` (`GROUPS` lists which field is whose, not where it may
//! act). Then serde reads the grouped table into the types, where each kind, source and
//! predictor carries only its own fields. Whether a field can act is the types' answer: a
//! field the typed law does not keep (written back, it is missing) is refused, and where it
//! would act is found by asking the types again with the law's other kinds and variants. The
//! checks that no type expresses (a field pair within one variant, and what depends on the
//! task) are [`DesiredSpec::check`] and [`DesiredSpec::check_on`].

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serializer};
use toml::{Table, Value};

use super::*;

/// A field of a law that cannot be read: the field, its value as written, why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    /// The field as written in the flat table (`period_s`).
    pub field: String,
    /// Its value as written (TOML).
    pub value: String,
    /// What is wrong.
    pub reason: String,
}

/// How a group's tag field is written.
#[derive(Debug, Clone, Copy)]
enum Form {
    /// No tag: the fields always belong together.
    Always,
    /// A string naming the variant (`predictor = "oscillation"`), this one when absent.
    Kind(&'static str),
    /// `true` (the fields apply) or `false`.
    Flag,
    /// `"none"`, `"identify"` or a file's path.
    Feedforward,
}

/// One part of a law: its name in the grouped table, its tag field and form, its fields.
struct Group {
    name: &'static str,
    tag: &'static str,
    form: Form,
    keys: &'static [&'static str],
    /// The tag's values with fields of their own (where a refused field is looked for).
    values: fn() -> Vec<Value>,
}

fn names<T: std::fmt::Display>(all: &[T]) -> Vec<Value> {
    all.iter().map(|v| Value::String(v.to_string())).collect()
}

/// Which field is whose (the law's own fields, `kind`, `name`, `n_d`, ... are in none).
const GROUPS: &[Group] = &[
    Group {
        name: "sensing",
        tag: "",
        form: Form::Always,
        keys: &["kappa", "time_offset_ms", "sensor"],
        values: Vec::new,
    },
    Group {
        name: "source",
        tag: "source",
        form: Form::Kind("measured"),
        keys: &[
            "k_delta",
            "observer_dead_time_cycles",
            "observer_time_constant_ms",
        ],
        values: || names(SourceKind::ALL),
    },
    Group {
        name: "predictor",
        tag: "predictor",
        form: Form::Kind("hold"),
        keys: &[
            "n_p",
            "latency_cycles",
            "fit_contour_seed",
            "fit_duration_s",
            "ridge",
            "predictor_file",
            "map_bin_m",
            "map_file",
            "map_command_limit",
            "forgetting",
            "supervise",
            "period_s",
            "estimate_period",
            "gravity_m_s2",
        ],
        values: || names(PredictorKind::ALL),
    },
    Group {
        name: "smoothing",
        tag: "smoothing",
        form: Form::Flag,
        keys: &["smoothing_max_speed_m_s", "smoothing_max_accel_m_s2"],
        values: || vec![Value::Boolean(true)],
    },
    Group {
        name: "feedforward",
        tag: "feedforward",
        form: Form::Feedforward,
        keys: &["identify_duration_s", "identify_max_n_d"],
        values: || vec![Value::String("identify".into())],
    },
];

impl Group {
    /// The tag's value when it is not written.
    fn default_tag(&self) -> Value {
        match self.form {
            Form::Kind(d) => Value::String(d.into()),
            Form::Feedforward => Value::String("none".into()),
            Form::Always | Form::Flag => Value::Boolean(false),
        }
    }
}

fn group_of(key: &str) -> Option<&'static Group> {
    GROUPS
        .iter()
        .find(|g| g.tag == key || g.keys.contains(&key))
}

/// The flat table grouped (see the module docs); a tag of the wrong type is refused here.
fn grouped(flat: &Table) -> Result<Table, FieldError> {
    let mut out = flat.clone();
    out.entry("kind")
        .or_insert_with(|| Value::String(LawKind::Desired.to_string()));
    for g in GROUPS {
        let tag = if g.tag.is_empty() {
            None
        } else {
            out.remove(g.tag)
        };
        let mut sub: Table = g
            .keys
            .iter()
            .filter_map(|k| out.remove(*k).map(|v| ((*k).to_owned(), v)))
            .collect();
        let wrong = |v: &Value, what: &str| FieldError {
            field: g.tag.to_owned(),
            value: v.to_string(),
            reason: format!("must be {what}"),
        };
        let kind = |v: &str| Value::String(v.to_owned());
        match (g.form, tag) {
            (Form::Always, _) | (Form::Kind(_) | Form::Feedforward, None) if sub.is_empty() => {
                continue;
            }
            (Form::Always, _) => {}
            (Form::Kind(_), t) => {
                sub.insert("kind".into(), t.unwrap_or_else(|| g.default_tag()));
            }
            (Form::Flag, Some(Value::Boolean(true))) => {}
            (Form::Flag, t @ (Some(Value::Boolean(false)) | None)) => {
                // Off: the limits stay where nothing reads them (and are refused).
                out.extend(sub);
                if let Some(t) = t {
                    out.insert(g.name.into(), t);
                }
                continue;
            }
            (Form::Flag, Some(v)) => return Err(wrong(&v, "true or false")),
            (Form::Feedforward, None) => {
                sub.insert("kind".into(), g.default_tag());
            }
            (Form::Feedforward, Some(Value::String(s))) if s.is_empty() => {
                return Err(wrong(
                    &Value::String(s),
                    "\"none\", \"identify\" or a file's path",
                ));
            }
            (Form::Feedforward, Some(Value::String(s))) => match s.as_str() {
                "none" | "identify" => {
                    sub.insert("kind".into(), kind(&s));
                }
                _ => {
                    sub.insert("kind".into(), kind("file"));
                    sub.insert("path".into(), Value::String(s));
                }
            },
            (Form::Feedforward, Some(v)) => {
                return Err(wrong(&v, "\"none\", \"identify\" or a file's path"));
            }
        }
        out.insert(g.name.into(), Value::Table(sub));
    }
    Ok(out)
}

/// The grouped table flat again (the inverse of [`grouped`]).
fn flattened(mut nested: Table) -> Table {
    for g in GROUPS {
        let Some(v) = nested.remove(g.name) else {
            continue;
        };
        let Value::Table(mut t) = v else {
            // A flag that is off.
            nested.insert(g.tag.into(), v);
            continue;
        };
        match g.form {
            Form::Always => {}
            Form::Kind(_) => {
                if let Some(k) = t.remove("kind") {
                    nested.insert(g.tag.into(), k);
                }
            }
            Form::Flag => {
                nested.insert(g.tag.into(), Value::Boolean(true));
            }
            Form::Feedforward => {
                let k = t.remove("kind");
                let path = t.remove("path");
                if let Some(v) = path.or(k) {
                    nested.insert(g.tag.into(), v);
                }
            }
        }
        nested.extend(t);
    }
    nested
}

/// The law as a flat table, every field it keeps written (its defaults included).
pub fn to_flat(spec: &LawSpec) -> Table {
    match Value::try_from(spec) {
        Ok(Value::Table(t)) => flattened(t),
        // The types are tables of numbers, strings and arrays: always written as one.
        _ => Table::new(),
    }
}

/// The typed law of a flat table, without asking whether every field acts.
fn typed(flat: &Table) -> Result<(LawSpec, Table), String> {
    let nested = grouped(flat).map_err(|e| e.reason)?;
    let spec: LawSpec = Value::Table(nested)
        .try_into()
        .map_err(|e: toml::de::Error| e.message().to_owned())?;
    let back = to_flat(&spec);
    Ok((spec, back))
}

/// Whether `key = value` acts in the law `base` with it added.
fn acts(base: &[(&str, Value)], key: &str, value: &Value) -> bool {
    let mut t: Table = base
        .iter()
        .map(|(k, v)| ((*k).to_owned(), v.clone()))
        .collect();
    t.insert(key.to_owned(), value.clone());
    typed(&t).is_ok_and(|(_, back)| back.contains_key(key))
}

/// `tag = value` as written.
fn shown(tag: &str, v: &Value) -> String {
    format!("{tag} = {v}")
}

/// Why `key = value` does nothing in `flat`, and where it would act.
fn cannot_act(key: &str, value: &Value, flat: &Table) -> String {
    let kind = flat
        .get("kind")
        .cloned()
        .unwrap_or_else(|| Value::String(LawKind::Desired.to_string()));
    let group = group_of(key).filter(|g| g.tag != key && !g.tag.is_empty());
    let tags = group.map_or_else(Vec::new, |g| (g.values)());
    // The law's own kind with another variant of the field's group, then the other kinds.
    let mut found: Vec<String> = Vec::new();
    let mut here = shown("kind", &kind);
    if let Some(g) = group {
        found = tags
            .iter()
            .filter(|t| acts(&[("kind", kind.clone()), (g.tag, (*t).clone())], key, value))
            .map(|t| shown(g.tag, t))
            .collect();
        if !found.is_empty() {
            let t = flat.get(g.tag).cloned().unwrap_or_else(|| g.default_tag());
            here = shown(g.tag, &t);
        }
    }
    if found.is_empty() {
        for k in names(LawKind::ALL).into_iter().filter(|k| *k != kind) {
            if acts(&[("kind", k.clone())], key, value) {
                found.push(shown("kind", &k));
            } else if let Some(g) = group {
                found.extend(
                    tags.iter()
                        .filter(|t| acts(&[("kind", k.clone()), (g.tag, (*t).clone())], key, value))
                        .map(|t| format!("{} and {}", shown("kind", &k), shown(g.tag, t))),
                );
            }
        }
    }
    match found.as_slice() {
        [] => match nearest(key) {
            Some(n) => format!("is not a field of a law: did you mean {n}?"),
            None => "is not a field of a law (docs/scenarios.md lists them)".to_owned(),
        },
        [one] => format!("does nothing for {here}: acts only with {one}"),
        [init @ .., last] => format!(
            "does nothing for {here}: acts only with {} or {last}",
            init.join(", ")
        ),
    }
}

/// The field of some law nearest `key` by edit distance (at most a third of its letters off).
fn nearest(key: &str) -> Option<String> {
    let mut fields: Vec<String> = [
        LawSpec::Pd(PdSpec::default()),
        LawSpec::Desired(DesiredSpec::default()),
    ]
    .iter()
    .flat_map(|l| to_flat(l).into_iter().map(|(k, _)| k))
    .chain(
        GROUPS
            .iter()
            .flat_map(|g| g.keys.iter().map(|k| (*k).to_owned())),
    )
    .collect();
    fields.sort();
    fields.dedup();
    fields
        .into_iter()
        .map(|f| (edit_distance(key, &f), f))
        .filter(|(d, _)| *d <= key.chars().count().div_ceil(3))
        .min()
        .map(|(_, f)| f)
}

/// Levenshtein distance of two short strings.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let here = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(here + 1);
            prev = here;
        }
    }
    row[b.len()]
}

/// The typed law of a flat `[[law]]` table: every field read, every field acting where it is
/// written (else refused with where it acts), the pairs within a variant checked.
pub fn from_flat(flat: &Table) -> Result<LawSpec, FieldError> {
    // A part's name is the grouped form's, not a field of the file (`sensing`).
    if let Some((k, v)) = flat.iter().find(|(k, _)| {
        GROUPS
            .iter()
            .any(|g| g.name == k.as_str() && g.tag != k.as_str())
    }) {
        return Err(FieldError {
            field: k.clone(),
            value: v.to_string(),
            reason: "is not a field of a law (docs/scenarios.md lists them)".into(),
        });
    }
    let (spec, back) = match typed(flat) {
        Ok(x) => x,
        Err(whole) => return Err(culprit(flat, whole)),
    };
    if let Some((k, v)) = flat.iter().find(|(k, _)| !back.contains_key(*k)) {
        return Err(FieldError {
            field: k.clone(),
            value: v.to_string(),
            reason: cannot_act(k, v, flat),
        });
    }
    if let LawSpec::Desired(d) = &spec {
        d.check()?;
    }
    Ok(spec)
}

/// The field that makes `flat` unreadable, found by reading each alone (with the law's kind
/// and its group's tag): `kind` first, then the tags, then the others.
fn culprit(flat: &Table, whole: String) -> FieldError {
    let order = |k: &str| match k {
        "kind" => 0,
        _ if GROUPS.iter().any(|g| g.tag == k) => 1,
        _ => 2,
    };
    let mut keys: Vec<&String> = flat.keys().collect();
    keys.sort_by_key(|k| order(k));
    for k in keys {
        // The field with the law's kind and, for a field of a tagged group, the group's tag.
        let mut alone = Table::new();
        let tag = group_of(k)
            .map(|g| g.tag)
            .filter(|t| !t.is_empty() && *t != k.as_str());
        for with in ["kind"].into_iter().chain(tag) {
            if let Some(v) = flat.get(with) {
                alone.insert(with.to_owned(), v.clone());
            }
        }
        alone.insert(k.clone(), flat[k].clone());
        if let Err(why) = typed(&alone) {
            return FieldError {
                field: k.clone(),
                value: flat[k].to_string(),
                reason: why,
            };
        }
    }
    FieldError {
        field: "kind".into(),
        value: flat.get("kind").map_or_else(String::new, Value::to_string),
        reason: whole,
    }
}

/// The separator of a field error passed through serde's string errors (see
/// [`crate::scenario::toml_error`], which takes it apart again).
pub(crate) const MARK: char = '\u{1f}';

/// `[[law]]` tables read with [`from_flat`] (for `#[serde(deserialize_with)]`); an error
/// names `law[i].field`.
pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<LawSpec>, D::Error> {
    Vec::<Table>::deserialize(d)?
        .iter()
        .enumerate()
        .map(|(i, t)| {
            from_flat(t).map_err(|e| {
                D::Error::custom(format!(
                    "{MARK}law[{i}].{}{MARK}{}{MARK}{}",
                    e.field, e.value, e.reason
                ))
            })
        })
        .collect()
}

/// The laws written flat (for `#[serde(serialize_with)]`).
pub(crate) fn serialize<S: Serializer>(laws: &[LawSpec], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(laws.iter().map(to_flat))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every `[[law]]` of the shipped scenarios, as written.
    fn shipped() -> Vec<(String, Table)> {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../experiments");
        let mut out = Vec::new();
        let mut files: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        files.sort();
        for p in files {
            let doc: Table = toml::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            if let Some(Value::Array(laws)) = doc.get("law") {
                for (i, l) in laws.iter().enumerate() {
                    let Value::Table(t) = l else { panic!() };
                    out.push((format!("{}: law[{i}]", p.display()), t.clone()));
                }
            }
        }
        assert!(out.len() > 80, "{} laws", out.len());
        out
    }

    /// A value of the same type, different from `v`.
    fn other(v: &Value) -> Value {
        match v {
            Value::Integer(i) => Value::Integer(i + 1),
            Value::Float(f) => Value::Float(f * 0.5 + 0.25),
            Value::Boolean(b) => Value::Boolean(!b),
            Value::String(s) => Value::String(format!("{s}2")),
            Value::Array(a) if a.is_empty() => Value::Array(a.clone()),
            Value::Array(a) => Value::Array(a.iter().map(other).collect()),
            x => x.clone(),
        }
    }

    #[test]
    fn every_shipped_law_reads_writes_and_reads_back_the_same() {
        for (at, t) in shipped() {
            let spec = from_flat(&t).unwrap_or_else(|e| panic!("{at}: {e:?}"));
            let back = to_flat(&spec);
            assert_eq!(from_flat(&back), Ok(spec.clone()), "{at}");
            for k in t.keys() {
                assert!(back.contains_key(k), "{at}: {k} not written back");
            }
        }
    }

    /// No field is read and then ignored: changing any field of a shipped law changes the typed
    /// law (or is refused, e.g. a tag to a variant the other fields do not fit).
    #[test]
    fn every_field_a_law_accepts_changes_the_law() {
        let mut changed = 0;
        for (at, t) in shipped() {
            let spec = from_flat(&t).unwrap();
            for (k, v) in &t {
                let w = other(v);
                if w == *v {
                    continue;
                }
                let mut u = t.clone();
                u.insert(k.clone(), w);
                if let Ok(s) = from_flat(&u) {
                    assert_ne!(s, spec, "{at}: {k} changed and the law did not");
                    changed += 1;
                }
            }
        }
        assert!(changed > 300, "{changed}");
    }

    /// Each field of a group is kept by some variant, and refused by another with where it
    /// acts (the group table and the types agree).
    #[test]
    fn every_grouped_field_acts_somewhere_and_is_refused_elsewhere_with_where() {
        for g in GROUPS {
            for k in g.keys {
                let v = match *k {
                    "predictor_file" => Value::String("p.toml".into()),
                    "map_file" => Value::String("m.toml".into()),
                    "supervise" | "estimate_period" => Value::Boolean(true),
                    "gravity_m_s2" => Value::Array(vec![Value::Float(0.0); 3]),
                    "k_delta"
                    | "n_p"
                    | "latency_cycles"
                    | "observer_dead_time_cycles"
                    | "fit_contour_seed"
                    | "identify_max_n_d"
                    | "sensor" => Value::Integer(1),
                    _ => Value::Float(0.5),
                };
                // Refused on the reference law with where it acts (so it acts somewhere).
                let mut alone = Table::new();
                alone.insert("kind".into(), Value::String("reference".into()));
                alone.insert((*k).into(), v);
                let e = from_flat(&alone).unwrap_err();
                assert_eq!(e.field, *k);
                assert!(e.reason.contains("acts only with"), "{k}: {}", e.reason);
            }
        }
    }

    #[test]
    fn a_refusal_names_the_field_the_value_and_where_it_acts() {
        let read = |text: &str| from_flat(&toml::from_str(text).unwrap());
        let e = read("predictor = \"linear\"\nperiod_s = 2.0").unwrap_err();
        assert_eq!((e.field.as_str(), e.value.as_str()), ("period_s", "2.0"));
        assert_eq!(
            e.reason,
            "does nothing for predictor = \"linear\": acts only with predictor = \"oscillation\""
        );
        let e = read("kind = \"pd\"\nsmoothing = true").unwrap_err();
        assert_eq!(e.field, "smoothing");
        assert!(e.reason.contains("kind = \"desired\""), "{}", e.reason);
        let e = read("kind = \"pd\"\nkp = [1.0, 2.0]").unwrap_err();
        assert_eq!(e.field, "kp");
        assert!(e.reason.contains("expected 3 values"), "{}", e.reason);
        let e = read("predictor = \"oscilation\"").unwrap_err();
        assert_eq!(e.field, "predictor");
        assert!(e.reason.contains("unknown variant"), "{}", e.reason);
        let e = read("kind = \"desired\"\nn_dd = 3").unwrap_err();
        assert!(e.reason.contains("did you mean n_d"), "{}", e.reason);
        // The grouped form's part names are not fields of the file.
        let e = read("sensing = { kappa = 2.0 }").unwrap_err();
        assert_eq!(e.field, "sensing");
        assert!(e.reason.contains("not a field"), "{}", e.reason);
        // Accepted: the defaults written out, and a smoothing that is off with no limits.
        assert_eq!(
            read("kind = \"desired\"\npredictor = \"hold\"\nsource = \"measured\"\nsmoothing = false\nfeedforward = \"none\"")
                .unwrap(),
            LawSpec::default()
        );
        assert_eq!(
            read("feedforward = \"inner.toml\"").unwrap(),
            LawSpec::Desired(DesiredSpec {
                feedforward: FeedforwardSpec::File("inner.toml".into()),
                ..DesiredSpec::default()
            })
        );
    }
}
