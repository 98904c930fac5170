//! Where the fields of the cell's sections act: `[reference]`, `[environment]` and each
//! `[[sensor]]` are one flat table whose `kind` (and the environment's `shape`, `wall` and
//! `csv`) decide which of its fields are read. A field written where it is not read — a force
//! sensor's `tip_m` on a camera, a fixed pose's `xyz_m` on an arc, a step height on a
//! harmonic contour — is refused with where it acts, never ignored.
//!
//! Unlike the laws ([`crate::laws::flat`], typed), these sections stay flat structs read by
//! the resolver, and the rules are data: [`SECTIONS`], one line per field that does not act
//! everywhere, written from what the resolver and the simulator's environment builder read
//! (the tests check that every field and tag named exists; every shipped scenario passes).

use toml::{Table, Value};

use super::ScenarioError;

/// All of these hold: each tag's value (as written, else its default; `""`: not written and
/// without a default) is one of the values listed.
type When = &'static [(&'static str, &'static [&'static str])];

/// A field and where it acts: under any one of the alternatives.
struct Acts {
    field: &'static str,
    any: &'static [When],
}

/// A section: its name, its tags' defaults, and its fields that do not act everywhere.
struct Section {
    name: &'static str,
    defaults: &'static [(&'static str, &'static str)],
    rules: &'static [Acts],
}

const fn acts(field: &'static str, any: &'static [When]) -> Acts {
    Acts { field, any }
}

const ARC: When = &[("kind", &["arc"])];
const CAMERA: When = &[("kind", &["camera"])];
const FORCE: When = &[("kind", &["force"])];
const CONTOUR: When = &[("kind", &["contour"])];
const GENERATED: When = &[("kind", &["contour"]), ("csv", &[""])];
const CORNERED: When = &[
    ("kind", &["contour"]),
    ("csv", &[""]),
    ("shape", &["harmonics", "triangle", "steps"]),
];
const HARMONICS: When = &[
    ("kind", &["contour"]),
    ("csv", &[""]),
    ("shape", &["harmonics"]),
];
const WALL: When = &[("kind", &["contour"]), ("wall", &["outside", "inside"])];

/// The rules (the resolver and the simulator's environment builder read exactly these).
const SECTIONS: &[Section] = &[
    Section {
        name: "reference",
        defaults: &[("kind", "arc")],
        rules: &[
            acts("xyz_m", &[&[("kind", &["fixed"])]]),
            acts("radius_m", &[ARC]),
            acts("height_m", &[ARC]),
            acts("speed_m_s", &[ARC]),
            acts("angle_min_deg", &[ARC]),
            acts("angle_max_deg", &[ARC]),
            acts("reversal_s", &[ARC]),
        ],
    },
    Section {
        name: "sensor",
        defaults: &[("kind", "camera")],
        rules: &[
            acts("measured", &[CAMERA]),
            acts("scale", &[CAMERA]),
            acts("fov_half_width_m", &[CAMERA]),
            acts("lookahead_m", &[CAMERA]),
            acts("standoff_m", &[CAMERA]),
            acts("tip_m", &[FORCE]),
            acts("compliance_m_per_n", &[FORCE]),
            acts("compliance_rad_per_nm", &[FORCE]),
        ],
    },
    Section {
        name: "environment",
        defaults: &[
            ("kind", "contour"),
            ("shape", "harmonics"),
            ("wall", "none"),
        ],
        rules: &[
            acts("radius_m", &[GENERATED]),
            acts("z_m", &[CONTOUR]),
            acts("amplitude_m", &[CORNERED]),
            acts("min_wavelength_m", &[CORNERED]),
            acts("max_wavelength_m", &[CORNERED]),
            acts("smoothness", &[HARMONICS]),
            acts("components", &[HARMONICS]),
            acts("shape", &[GENERATED]),
            acts(
                "step_m",
                &[&[
                    ("kind", &["contour"]),
                    ("csv", &[""]),
                    ("shape", &["steps"]),
                ]],
            ),
            acts("contour_seed", &[GENERATED]),
            acts("csv", &[CONTOUR]),
            acts("wall", &[CONTOUR]),
            acts("wall_from_deg", &[WALL]),
            acts("wall_to_deg", &[WALL]),
            acts("stiffness_n_m", &[WALL, &[("kind", &["block"])]]),
            acts(
                "point_m",
                &[&[("kind", &["block", "conveyor", "parabola", "oscillation"])]],
            ),
            acts("normal", &[&[("kind", &["block"])]]),
            acts("velocity_m_s", &[&[("kind", &["conveyor", "parabola"])]]),
            acts("speed_changes", &[&[("kind", &["conveyor"])]]),
            acts("gravity_m_s2", &[&[("kind", &["parabola"])]]),
            acts("amplitude_vec_m", &[&[("kind", &["oscillation"])]]),
            acts("period_s", &[&[("kind", &["oscillation"])]]),
            acts("phase_deg", &[&[("kind", &["oscillation"])]]),
            acts("period_drift_s_per_s", &[&[("kind", &["oscillation"])]]),
            acts("sway_m", &[CONTOUR]),
            acts("sway_period_s", &[CONTOUR]),
        ],
    },
];

/// A tag's value in `t` as the rules compare it (strings as written; anything else as TOML).
fn tag(t: &Table, s: &Section, name: &str) -> String {
    match t.get(name) {
        Some(Value::String(v)) => v.clone(),
        Some(v) => v.to_string(),
        None => s
            .defaults
            .iter()
            .find(|(k, _)| *k == name)
            .map_or(String::new(), |(_, d)| (*d).to_owned()),
    }
}

/// `tag = "a"` or `tag = "a", "b"`; `without tag` for "not written".
fn shown(w: When) -> String {
    w.iter()
        .map(|(tag, values)| match *values {
            [""] => format!("without {tag}"),
            _ => format!(
                "{tag} = {}",
                values
                    .iter()
                    .map(|v| format!("\"{v}\""))
                    .collect::<Vec<_>>()
                    .join(" or ")
            ),
        })
        .collect::<Vec<_>>()
        .join(" and ")
}

/// Whether every condition of `w` holds in `t`.
fn holds(t: &Table, s: &Section, w: When) -> bool {
    w.iter()
        .all(|(name, values)| values.contains(&tag(t, s, name).as_str()))
}

/// The rule of field `k` of `t` if it does not act there.
fn dead<'s>(t: &Table, s: &'s Section, k: &str) -> Option<&'s Acts> {
    let rule = s.rules.iter().find(|r| r.field == k)?;
    (!rule.any.iter().any(|w| holds(t, s, w))).then_some(rule)
}

/// The first field of `t` (section `s`, shown as `at`) written where it does not act.
fn refused(t: &Table, s: &Section, at: &str, file: &str) -> Option<ScenarioError> {
    let (k, v, rule) = t
        .iter()
        .find_map(|(k, v)| dead(t, s, k).map(|r| (k, v, r)))?;
    // What stands in the way: the first alternative's conditions that fail here.
    let here: Vec<String> = rule.any[0]
        .iter()
        .filter(|(name, values)| !values.contains(&tag(t, s, name).as_str()))
        .map(|(name, _)| match tag(t, s, name).as_str() {
            "" => format!("without {name}"),
            v if t.get(*name).is_some_and(|x| !x.is_str()) => format!("{name} = {v}"),
            v if *name == "csv" => format!("with {name} = \"{v}\""),
            v => format!("{name} = \"{v}\""),
        })
        .collect();
    Some(ScenarioError {
        file: file.to_owned(),
        field: format!("{at}.{k}"),
        value: v.to_string(),
        reason: format!(
            "does nothing {}: acts only with {}",
            if here.iter().all(|h| h.starts_with("with")) {
                here.join(" and ")
            } else {
                format!("for {}", here.join(" and "))
            },
            rule.any
                .iter()
                .map(|w| shown(w))
                .collect::<Vec<_>>()
                .join(", or with ")
        ),
    })
}

/// Removes from `doc` (a whole scenario as a table) every field of the cell's sections that
/// does not act: a scenario written out (a run's `scenario.toml`) holds its fields only.
pub fn strip_dead(doc: &mut Table) {
    for s in SECTIONS {
        let tables: Vec<&mut Table> = match doc.get_mut(s.name) {
            Some(Value::Table(t)) => vec![t],
            Some(Value::Array(a)) => a.iter_mut().filter_map(Value::as_table_mut).collect(),
            _ => Vec::new(),
        };
        for t in tables {
            let gone: Vec<String> = t
                .keys()
                .filter(|k| dead(t, s, k).is_some())
                .cloned()
                .collect();
            for k in gone {
                t.remove(&k);
            }
        }
    }
}

/// Refuses a field of `[reference]`, `[environment]` or a `[[sensor]]` of the parsed `doc`
/// written where it does not act.
pub fn check_written(doc: &Table, file: &str) -> Result<(), ScenarioError> {
    for s in SECTIONS {
        let tables: Vec<(String, &Table)> = match doc.get(s.name) {
            Some(Value::Table(t)) => vec![(s.name.to_owned(), t)],
            Some(Value::Array(a)) => a
                .iter()
                .enumerate()
                .filter_map(|(i, x)| x.as_table().map(|t| (format!("{}[{i}]", s.name), t)))
                .collect(),
            _ => Vec::new(),
        };
        for (at, t) in tables {
            if let Some(e) = refused(t, s, &at, file) {
                return Err(e);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// Every field named by a rule is a field of its section.
    #[test]
    fn the_rules_name_fields_of_their_sections() {
        let s = Scenario {
            sensor: vec![Default::default()],
            ..Scenario::default()
        };
        let Value::Table(doc) = Value::try_from(&s).unwrap() else {
            panic!()
        };
        for sec in SECTIONS {
            let t = match &doc[sec.name] {
                Value::Table(t) => t.clone(),
                Value::Array(a) => a[0].as_table().unwrap().clone(),
                _ => panic!(),
            };
            for r in sec.rules {
                // Optional fields (`csv`, `contour_seed`) are not written when unset.
                assert!(
                    t.contains_key(r.field) || ["csv", "contour_seed"].contains(&r.field),
                    "{}.{}",
                    sec.name,
                    r.field
                );
                for w in r.any {
                    for (tag, _) in *w {
                        assert!(t.contains_key(*tag) || *tag == "csv", "{}.{tag}", sec.name);
                    }
                }
            }
        }
    }

    #[test]
    fn a_field_where_it_does_not_act_is_refused_with_where_it_acts() {
        let read = |text: &str| check_written(&toml::from_str(text).unwrap(), "f.toml");
        let e = read("[[sensor]]\nkind = \"camera\"\n\n[[sensor]]\nkind = \"camera\"\ntip_m = [0.0, 0.0, 0.2]\n").unwrap_err();
        assert_eq!(e.field, "sensor[1].tip_m");
        assert_eq!(
            e.reason,
            "does nothing for kind = \"camera\": acts only with kind = \"force\""
        );
        let e = read("[reference]\nxyz_m = [1.0, 0.0, 0.5]\n").unwrap_err();
        assert_eq!(e.field, "reference.xyz_m");
        assert!(e.reason.contains("kind = \"fixed\""), "{}", e.reason);
        let e = read("[environment]\nstep_m = 0.01\n").unwrap_err();
        assert!(e.reason.contains("shape = \"steps\""), "{}", e.reason);
        let e = read("[environment]\ncsv = \"c.csv\"\namplitude_m = 0.01\n").unwrap_err();
        assert!(e.reason.contains("without csv"), "{}", e.reason);
        let e = read("[environment]\nkind = \"contour\"\nstiffness_n_m = 1e4\n").unwrap_err();
        assert!(
            e.reason
                .contains("wall = \"outside\" or \"inside\", or with kind = \"block\""),
            "{}",
            e.reason
        );
        // Accepted where they act.
        for ok in [
            "[[sensor]]\nkind = \"force\"\ntip_m = [0.0, 0.0, 0.2]\nnoise_std = 0.1\n",
            "[reference]\nkind = \"fixed\"\nxyz_m = [1.0, 0.0, 0.5]\ntool_abc_deg = [0.0, 180.0, 0.0]\n",
            "[environment]\nshape = \"steps\"\nstep_m = 0.01\namplitude_m = 0.02\n",
            "[environment]\nwall = \"outside\"\nstiffness_n_m = 1e4\nwall_from_deg = -10.0\n",
            "[environment]\nkind = \"block\"\nstiffness_n_m = 1e4\npoint_m = [1.0, 0.0, 0.0]\n",
            "[environment]\ncsv = \"c.csv\"\nz_m = 0.1\n",
        ] {
            read(ok).unwrap_or_else(|e| panic!("{ok}: {e}"));
        }
    }
}
