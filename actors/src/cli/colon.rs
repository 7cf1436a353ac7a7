//! One way to name a colon on the command line, for every command that takes
//! one (`render`, `datagen`, `eval`, `inspect-model`, `export-model`, and the
//! `[eval] models` of a sweep file): a built-in name (`c0`, `c1`, `c2`), an
//! experiment config (`.toml`: its `[colon]` section) or a mesh file (`.obj`,
//! `.stl`, `.ply`; read with `--unit-mm`, `--centerline`, `--reverse`).

use std::path::{Path, PathBuf};

use anyhow::bail;
use clap::Args;
use colonav::config::{ColonConfig, ColonModelName, ExperimentConfig, MeshColon};

/// What a `MODEL` argument names.
#[derive(Debug, Clone, PartialEq)]
pub enum ColonSpec {
    /// A built-in model.
    Builtin(ColonModelName),
    /// An experiment config whose `[colon]` section is used.
    Config(PathBuf),
    /// A mesh file of the wall.
    Mesh(PathBuf),
}

/// The accepted forms, for messages.
pub const FORMS: &str = "a built-in name (c0, c1, c2), an experiment config (.toml) or a mesh file (.obj, .stl, .ply)";

impl std::str::FromStr for ColonSpec {
    type Err = String;

    /// A built-in name, else a path classified by its extension (the file is
    /// read later, where a missing file is one clear line).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let unknown_name = match s.parse::<ColonModelName>() {
            Ok(name) => return Ok(ColonSpec::Builtin(name)),
            Err(e) => e,
        };
        let path = PathBuf::from(s);
        match path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).as_deref() {
            Some("toml") => Ok(ColonSpec::Config(path)),
            Some("obj" | "stl" | "ply") => Ok(ColonSpec::Mesh(path)),
            // No extension: the domain's sentence last (the Python binding says the same).
            None => Err(format!("not a config (.toml) or mesh file (.obj, .stl, .ply): {unknown_name}")),
            Some(_) => Err(format!("`{s}` is neither {FORMS}")),
        }
    }
}

/// How a mesh file is read (ignored for built-in names and configs).
#[derive(Debug, Clone, Default, Args)]
pub struct MeshOptions {
    /// For a mesh file: millimetres per file unit (default 1).
    #[arg(long, value_name = "MM")]
    pub unit_mm: Option<f32>,
    /// For a mesh file: a centerline CSV (x,y,z rows, same unit; default: traced through the mesh).
    #[arg(long, value_name = "CSV")]
    pub centerline: Option<PathBuf>,
    /// For a mesh file with two open ends: start at the other end.
    #[arg(long)]
    pub reverse: bool,
}

/// `--model MODEL` and the mesh options, flattened into a command's arguments.
#[derive(Debug, Clone, Default, Args)]
pub struct ColonArgs {
    /// Colon model: a built-in name (c0, c1, c2), an experiment config
    /// (.toml: its [colon] section) or a mesh file (.obj, .stl, .ply).
    #[arg(long = "model", value_name = "MODEL", value_parser = parse_spec)]
    pub model: Option<ColonSpec>,
    #[command(flatten)]
    pub mesh: MeshOptions,
}

/// clap's parser of [`ColonSpec`].
pub fn parse_spec(s: &str) -> Result<ColonSpec, String> {
    s.parse()
}

impl ColonArgs {
    /// Replaces `cfg.colon` with the named model, if `--model` was given.
    pub fn apply(&self, cfg: &mut ExperimentConfig) -> anyhow::Result<()> {
        match &self.model {
            Some(spec) => {
                cfg.colon = colon_config(spec, &self.mesh, Some(&cfg.colon))?;
                Ok(())
            }
            None => check_unused(&self.mesh, "--model"),
        }
    }
}

/// The `[colon]` section a spec names. A built-in name or a mesh file keeps
/// the contact material of `base` (if given); a config brings its own
/// `[colon]` section whole.
pub fn colon_config(spec: &ColonSpec, mesh: &MeshOptions, base: Option<&ColonConfig>) -> anyhow::Result<ColonConfig> {
    let mut out = base.cloned().unwrap_or_default();
    match spec {
        ColonSpec::Builtin(name) => {
            check_unused(mesh, "a built-in model")?;
            out.set_builtin(*name);
        }
        ColonSpec::Config(path) => {
            check_unused(mesh, "a config file (its [colon.mesh] section says how to read a mesh)")?;
            out = ExperimentConfig::load(path)?.colon;
        }
        ColonSpec::Mesh(path) => {
            let m = MeshColon {
                unit_mm: mesh.unit_mm.unwrap_or(1.0),
                centerline: mesh.centerline.as_ref().map(|c| std::path::absolute(c).unwrap_or_else(|_| c.clone())),
                reverse: mesh.reverse,
                ..MeshColon::new(std::path::absolute(path).unwrap_or_else(|_| path.clone()))
            };
            out.model = None;
            out.procedural = None;
            out.mesh = Some(m);
            // The same range checks as a `[colon.mesh]` section in a file.
            let probe = ExperimentConfig { colon: out.clone(), ..ExperimentConfig::default() };
            probe.validate().map_err(|(field, msg)| anyhow::anyhow!("{}: `{field}` {msg}", path.display()))?;
        }
    }
    Ok(out)
}

/// Mesh options given without a mesh file are a mistake worth one line.
fn check_unused(mesh: &MeshOptions, what: &str) -> anyhow::Result<()> {
    let given: Vec<&str> = [
        mesh.unit_mm.map(|_| "--unit-mm"),
        mesh.centerline.as_ref().map(|_| "--centerline"),
        mesh.reverse.then_some("--reverse"),
    ]
    .into_iter()
    .flatten()
    .collect();
    if !given.is_empty() {
        bail!("{} appl{} only to a mesh file, not to {what}", given.join(", "), if given.len() == 1 { "ies" } else { "y" });
    }
    Ok(())
}

/// Resolves a spec relative to `dir` (the directory of the file that named it).
pub fn relative_to(spec: ColonSpec, dir: &Path) -> ColonSpec {
    match spec {
        ColonSpec::Config(p) if p.is_relative() => ColonSpec::Config(dir.join(p)),
        ColonSpec::Mesh(p) if p.is_relative() => ColonSpec::Mesh(dir.join(p)),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_configs_and_meshes_are_told_apart_by_form() {
        assert_eq!("C1".parse::<ColonSpec>().unwrap(), ColonSpec::Builtin(ColonModelName::C1));
        assert_eq!("a/b.toml".parse::<ColonSpec>().unwrap(), ColonSpec::Config("a/b.toml".into()));
        assert_eq!("m.PLY".parse::<ColonSpec>().unwrap(), ColonSpec::Mesh("m.PLY".into()));
        let e = "c9".parse::<ColonSpec>().unwrap_err();
        assert!(e.contains("c0, c1, c2") && e.contains(".toml") && e.contains(".obj"), "{e}");
    }

    #[test]
    fn a_spec_replaces_the_anatomy_and_mesh_options_need_a_mesh() {
        let base = ColonConfig { friction: 0.7, ..ColonConfig::default() };
        let c = colon_config(&ColonSpec::Builtin(ColonModelName::C2), &MeshOptions::default(), Some(&base)).unwrap();
        assert_eq!((c.label().as_str(), c.friction), ("c2", 0.7));
        let opts = MeshOptions { unit_mm: Some(10.0), ..Default::default() };
        let c = colon_config(&ColonSpec::Mesh("/x/wall.stl".into()), &opts, Some(&base)).unwrap();
        assert!(c.model.is_none() && c.mesh.as_ref().is_some_and(|m| m.unit_mm == 10.0) && c.label() == "wall");
        let e = colon_config(&ColonSpec::Builtin(ColonModelName::C1), &opts, None).unwrap_err().to_string();
        assert!(e.contains("--unit-mm") && e.contains("only to a mesh file"), "{e}");
        let bad = MeshOptions { unit_mm: Some(0.0), ..Default::default() };
        let e = colon_config(&ColonSpec::Mesh("/x/wall.stl".into()), &bad, None).unwrap_err().to_string();
        assert!(e.contains("colon.mesh.unit_mm"), "{e}");
    }
}
