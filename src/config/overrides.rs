//! `--set section.key=value`: command-line overrides of a TOML config,
//! applied to the parsed table *before* it is deserialised and validated, so
//! a bad key or value gets the same one-line error, naming the dotted field,
//! as the same mistake in the file.
//!
//! 1. `KEY=VALUE` splits at the first `=`; `KEY` is a dotted path
//!    (`ppo.gamma`, `colon.mesh.path`, `seed`).
//! 2. `VALUE` is read as a TOML value (`0.98`, `true`, `[64, 64]`,
//!    `{ path = "a.obj", unit_mm = 10.0 }`, `"text"`); anything that is not
//!    valid TOML is taken as a bare string (`colon.model=c1`), as Hydra does.
//! 3. Missing tables on the way are created; setting a key below a value that
//!    is not a table is an error naming that value.
//! 4. Keys a schema declares as *alternatives* (e.g. `ppo.minibatch_size` and
//!    `ppo.num_minibatches`) replace each other: setting one removes the others.
//! 5. Relative values of keys a schema declares as *paths* are taken relative
//!    to the working directory (where the user typed them), not to the config
//!    file's directory as paths written in the file are.

use std::path::{Path, PathBuf};
use std::str::FromStr;

/// One `--set KEY=VALUE`.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// Dotted key, e.g. `ppo.gamma`.
    pub key: String,
    /// The value, as TOML.
    pub value: toml::Value,
    /// Where it came from, for error messages: `--set KEY=VALUE` as typed,
    /// or the command-line flag it stands for (e.g. `--envs 8`).
    pub text: String,
}

impl FromStr for Override {
    type Err = String;

    /// Parses `KEY=VALUE` (see the module docs).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (key, raw) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected KEY=VALUE, e.g. ppo.gamma=0.98"))?;
        let key = key.trim();
        if key.is_empty() || key.split('.').any(|part| part.trim().is_empty()) {
            return Err(format!("`{s}`: the key must be a dotted path such as ppo.gamma"));
        }
        let key = key.split('.').map(str::trim).collect::<Vec<_>>().join(".");
        let raw = raw.trim();
        if raw.contains(['\n', '\r']) {
            return Err(format!("`{}`: the value must be on one line", s.escape_debug()));
        }
        // One TOML value and nothing else: "8#x" would read as 8 and a comment,
        // so a `#` outside a quoted string makes the whole text a bare string
        // (which then fails validation where a number is expected).
        let value = format!("v = {raw}")
            .parse::<toml::Table>()
            .ok()
            .filter(|t| t.len() == 1)
            .and_then(|mut t| t.remove("v"))
            .filter(|v| !raw.contains('#') || matches!(v, toml::Value::String(_)))
            .unwrap_or_else(|| toml::Value::String(raw.to_string()));
        Ok(Self { key, value, text: format!("--set {s}") })
    }
}

/// What a schema tells the override machinery about its keys.
#[derive(Debug, Clone, Copy, Default)]
pub struct OverrideRules<'a> {
    /// Groups of dotted keys that are alternative spellings of one setting:
    /// setting a key in (or below) one of them removes the group's others.
    pub alternatives: &'a [&'a [&'a str]],
    /// Dotted keys holding file paths (a string or an array of strings).
    pub paths: &'a [&'a str],
    /// Keys below an alternative that define it on their own (its only
    /// required field, e.g. `colon.mesh.path`): setting one replaces the
    /// other alternatives. Any other key below an alternative the table
    /// does not hold is refused, since it would swap in that alternative
    /// with defaults for everything else.
    pub defining: &'a [&'a str],
}

/// Applies `sets` in order to `table`; relative paths (per `rules.paths`) are
/// joined to `cwd`. Returns `(dotted field, message)` of the first override
/// that cannot be applied.
pub fn apply_overrides(table: &mut toml::Table, sets: &[Override], rules: &OverrideRules<'_>, cwd: &Path) -> Result<(), (String, String)> {
    for o in sets {
        let mut value = o.value.clone();
        absolutize(&o.key, &mut value, rules.paths, cwd);
        set(table, &o.key, value, rules)?;
    }
    Ok(())
}

/// Sets the dotted `key` of `table` to `value` (creating missing tables) and
/// drops the alternatives of `key` (see [`OverrideRules::alternatives`]).
pub fn set(table: &mut toml::Table, key: &str, value: toml::Value, rules: &OverrideRules<'_>) -> Result<(), (String, String)> {
    // A key *below* an alternative that is absent (`colon.procedural.seed`
    // while the file names `colon.model`) would swap the setting for a default
    // one without saying so: set the whole alternative instead.
    for group in rules.alternatives {
        if let Some(mine) = group.iter().find(|a| key.starts_with(&format!("{a}."))) {
            if !contains(table, mine) && !rules.defining.contains(&key) {
                if let Some(other) = group.iter().find(|a| *a != mine && contains(table, a)) {
                    return Err((
                        key.to_string(),
                        format!("the config sets `{other}`, not `{mine}`: give `{mine}` whole (e.g. --set '{mine}={{ ... }}') to replace it"),
                    ));
                }
            }
        }
    }
    drop_alternatives(table, key, rules);
    let parts: Vec<&str> = key.split('.').collect();
    let (last, parents) = parts.split_last().expect("a key has at least one part");
    let mut at = table;
    for (i, p) in parents.iter().enumerate() {
        let entry = at.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        match entry {
            toml::Value::Table(t) => at = t,
            other => {
                let here = parts[..=i].join(".");
                return Err((here, format!("is {}, not a table, so `{key}` cannot be set", kind(other))));
            }
        }
    }
    at.insert(last.to_string(), value);
    Ok(())
}

/// Removes from `table` the alternatives of `key` (the other members of a
/// group in [`OverrideRules::alternatives`] that `key` is in or below).
pub fn drop_alternatives(table: &mut toml::Table, key: &str, rules: &OverrideRules<'_>) {
    for group in rules.alternatives {
        if let Some(mine) = group.iter().find(|a| key == **a || key.starts_with(&format!("{a}."))) {
            for other in group.iter().filter(|a| *a != mine) {
                remove(table, other);
            }
        }
    }
}

/// The value at the dotted `key` of `table`, if present.
pub fn get<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, parents) = parts.split_last()?;
    let mut at = table;
    for p in parents {
        match at.get(*p) {
            Some(toml::Value::Table(t)) => at = t,
            _ => return None,
        }
    }
    at.get(*last)
}

/// Whether the dotted `key` is present in `table`.
pub fn contains(table: &toml::Table, key: &str) -> bool {
    let mut at = table;
    let parts: Vec<&str> = key.split('.').collect();
    let (last, parents) = parts.split_last().expect("a key has at least one part");
    for p in parents {
        match at.get(*p) {
            Some(toml::Value::Table(t)) => at = t,
            _ => return false,
        }
    }
    at.contains_key(*last)
}

/// Every leaf of `table` as a dotted key and its value (tables are walked,
/// arrays and other values are leaves): a TOML table of overrides, e.g. a
/// sweep variant's `overrides`, as a list of [`set`] calls.
pub fn leaves(table: &toml::Table) -> Vec<(String, toml::Value)> {
    fn walk(prefix: &str, t: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
        for (k, v) in t {
            let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
            match v {
                toml::Value::Table(sub) if !sub.is_empty() => walk(&key, sub, out),
                other => out.push((key, other.clone())),
            }
        }
    }
    let mut out = Vec::new();
    walk("", table, &mut out);
    out
}

fn remove(table: &mut toml::Table, key: &str) {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, parents) = parts.split_last().expect("a key has at least one part");
    let mut at = table;
    for p in parents {
        match at.get_mut(*p) {
            Some(toml::Value::Table(t)) => at = t,
            _ => return,
        }
    }
    at.remove(*last);
}

/// Joins relative path strings under `key` (the key itself, or path keys
/// inside an inline table given for a parent) to `cwd`.
fn absolutize(key: &str, value: &mut toml::Value, paths: &[&str], cwd: &Path) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t.iter_mut() {
                absolutize(&format!("{key}.{k}"), v, paths, cwd);
            }
        }
        _ if !paths.contains(&key) => {}
        toml::Value::String(s) => {
            let p = PathBuf::from(&*s);
            if p.is_relative() && !s.is_empty() {
                *s = cwd.join(p).to_string_lossy().into_owned();
            }
        }
        toml::Value::Array(items) => {
            for v in items {
                absolutize(key, v, paths, cwd);
            }
        }
        _ => {}
    }
}

fn kind(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a float",
        toml::Value::Boolean(_) => "a boolean",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
    }
}

/// The `--set` that concerns `field` (the override of that field, of a table
/// above it, or of a key below it — serde names the table for an unknown
/// key), for an error message; the last one wins as in [`apply_overrides`].
pub fn blame<'a>(sets: &'a [Override], field: &str) -> Option<&'a Override> {
    if field.is_empty() {
        return None;
    }
    let under = |a: &str, b: &str| a == b || a.starts_with(&format!("{b}.")) || a.starts_with(&format!("{b}["));
    sets.iter().rev().find(|o| under(field, &o.key) || under(&o.key, field))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn o(s: &str) -> Override {
        s.parse().unwrap()
    }

    const RULES: OverrideRules<'static> = OverrideRules {
        alternatives: &[&["ppo.minibatch_size", "ppo.num_minibatches"], &["colon.model", "colon.procedural", "colon.mesh"]],
        paths: &["colon.mesh.path", "nav.depth_weights", "data.train"],
        defining: &["colon.mesh.path"],
    };

    #[test]
    fn values_are_toml_or_bare_strings() {
        assert_eq!(o("ppo.gamma=0.98").value, toml::Value::Float(0.98));
        assert_eq!(o("train.envs = 8").value, toml::Value::Integer(8));
        assert_eq!(o("ppo.d2rl=false").value, toml::Value::Boolean(false));
        assert_eq!(o("colon.model=c1").value, toml::Value::String("c1".into()));
        assert_eq!(o("name=\"a b\"").value, toml::Value::String("a b".into()));
        assert_eq!(o("ppo.hidden=[64, 32]").value, toml::Value::Array(vec![64.into(), 32.into()]));
        assert_eq!(o("x=a=b").value, toml::Value::String("a=b".into()), "splits at the first =");
        assert_eq!(o(" ppo . gamma =1").key, "ppo.gamma");
        // Nothing after the value: a comment or a second key makes it a bare string.
        assert_eq!(o("train.envs=8#x").value, toml::Value::String("8#x".into()));
        assert_eq!(o("train.envs=8 # x").value, toml::Value::String("8 # x".into()));
        assert_eq!(o("name=\"a#b\"").value, toml::Value::String("a#b".into()));
        for bad in ["gamma", "=1", "ppo..gamma=1", ".x=1", "seed=1\nname = \"x\""] {
            assert!(bad.parse::<Override>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_key_below_an_absent_alternative_is_refused_not_swapped_in() {
        let mut t: toml::Table = "[colon]\nmodel = \"c1\"\n".parse().unwrap();
        let e = apply_overrides(&mut t, &[o("colon.procedural.seed=3")], &RULES, Path::new("/w")).unwrap_err();
        assert_eq!(e.0, "colon.procedural.seed");
        assert!(e.1.contains("sets `colon.model`, not `colon.procedural`"), "{}", e.1);
        assert_eq!(get(&t, "colon.model"), Some(&toml::Value::String("c1".into())), "the config is left as it was");
        // The whole table replaces the model; below it, keys then set as usual.
        apply_overrides(&mut t, &[o("colon.procedural={ seed = 3 }"), o("colon.procedural.seed=4")], &RULES, Path::new("/w")).unwrap();
        assert!(!contains(&t, "colon.model"));
        assert_eq!(get(&t, "colon.procedural.seed"), Some(&toml::Value::Integer(4)));
    }

    #[test]
    fn sets_create_tables_replace_values_and_name_a_non_table() {
        let mut t: toml::Table = "seed = 1\n[ppo]\ngamma = 0.9\n".parse().unwrap();
        apply_overrides(&mut t, &[o("ppo.gamma=0.5"), o("colon.mesh.unit_mm=10.0"), o("seed=7")], &RULES, Path::new("/w")).unwrap();
        assert_eq!(t["ppo"]["gamma"].as_float(), Some(0.5));
        assert_eq!(t["colon"]["mesh"]["unit_mm"].as_float(), Some(10.0));
        assert_eq!(t["seed"].as_integer(), Some(7));
        let e = apply_overrides(&mut t, &[o("seed.x=1")], &RULES, Path::new("/w")).unwrap_err();
        assert_eq!(e.0, "seed");
        assert!(e.1.contains("an integer, not a table") && e.1.contains("seed.x"), "{e:?}");
    }

    #[test]
    fn an_alternative_replaces_the_others() {
        let mut t: toml::Table = "[ppo]\nminibatch_size = 512\n[colon]\nmodel = \"c0\"\nfriction = 0.2\n".parse().unwrap();
        apply_overrides(&mut t, &[o("ppo.num_minibatches=2"), o("colon.mesh.path=/m.obj")], &RULES, Path::new("/w")).unwrap();
        assert!(!contains(&t, "ppo.minibatch_size") && contains(&t, "ppo.num_minibatches"));
        assert!(!contains(&t, "colon.model") && contains(&t, "colon.mesh.path") && contains(&t, "colon.friction"));
        apply_overrides(&mut t, &[o("colon.model=c1")], &RULES, Path::new("/w")).unwrap();
        assert!(!contains(&t, "colon.mesh") && t["colon"]["model"].as_str() == Some("c1"));
    }

    #[test]
    fn relative_paths_are_taken_from_the_working_directory() {
        let mut t = toml::Table::new();
        let sets = [o("nav.depth_weights=w/a.safetensors"), o("colon.mesh={ path = \"m.ply\", unit_mm = 2.0 }"), o("data.train=[\"a\", \"/b\"]")];
        apply_overrides(&mut t, &sets, &RULES, Path::new("/work")).unwrap();
        assert_eq!(t["nav"]["depth_weights"].as_str(), Some("/work/w/a.safetensors"));
        assert_eq!(t["colon"]["mesh"]["path"].as_str(), Some("/work/m.ply"));
        assert_eq!(t["data"]["train"], toml::Value::Array(vec!["/work/a".into(), "/b".into()]));
    }

    #[test]
    fn leaves_flatten_nested_tables() {
        let t: toml::Table = "a = 1\n[b]\nc = [1]\n[b.d]\ne = \"x\"\n".parse().unwrap();
        let keys: Vec<String> = leaves(&t).into_iter().map(|(k, _)| k).collect();
        assert_eq!(keys, ["a", "b.c", "b.d.e"]);
    }

    #[test]
    fn blame_finds_the_override_of_a_field_or_its_table() {
        let sets = [o("ppo.gamma=2"), o("camera.fov=1")];
        assert_eq!(blame(&sets, "ppo.gamma").map(|o| o.text.as_str()), Some("--set ppo.gamma=2"));
        assert_eq!(blame(&sets, "camera").map(|o| o.text.as_str()), Some("--set camera.fov=1"));
        assert!(blame(&sets, "ppo.horizon").is_none());
        assert!(blame(&sets, "").is_none());
    }
}
