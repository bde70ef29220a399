//! The keys of the previous release, read for one more: each is mapped to its new place
//! and named in one warning line ("time.viscosity is now isph.viscous_step"). A case
//! that gives a key under both names is refused.
use super::CaseError;
use crate::physics::InvalidValue;
use crate::schemes::SchemeKind;

/// Keys that moved, old → new.
const MOVED: &[(&str, &str)] = &[
    ("time.viscosity", "isph.viscous_step"),
    ("time.projection", "isph.projection"),
    ("sph.gradient", "isph.gradient"),
    ("sph.density_relaxation", "isph.density_relaxation"),
];

/// The table `[solver]` was, for each scheme: ISPH's pressure solver, or the pressure
/// solver of WCSPH's balanced start, which read it.
fn solver_table(scheme: SchemeKind) -> &'static str {
    match scheme {
        SchemeKind::Isph => "isph.pressure_solver",
        SchemeKind::Wcsph => "wcsph.balanced_start_solver",
    }
}

/// The new place of the dotted `key` if it is one of the previous release's, for a case
/// of `scheme`.
pub fn new_key(key: &str, scheme: SchemeKind) -> Option<String> {
    if let Some(&(_, new)) = MOVED.iter().find(|(old, _)| *old == key) {
        return Some(new.to_string());
    }
    match key.strip_prefix("solver") {
        Some("") => Some(solver_table(scheme).to_string()),
        Some(rest) if rest.starts_with('.') => Some(format!("{}{rest}", solver_table(scheme))),
        _ => None,
    }
}

/// The warning line for a key read under its old name.
pub fn moved(old: &str, new: &str) -> String {
    format!("{old} is now {new}")
}

/// Moves every key of the previous release in a parsed case file to its new place, and
/// returns the warning lines; a key given under both names is an error.
pub fn upgrade(table: &mut toml::Table, scheme: SchemeKind) -> Result<Vec<String>, CaseError> {
    let mut warnings = Vec::new();
    let mut old_keys: Vec<String> = MOVED.iter().map(|(old, _)| old.to_string()).collect();
    if let Some(toml::Value::Table(solver)) = table.get("solver") {
        old_keys.extend(solver.keys().map(|key| format!("solver.{key}")));
    } else if table.contains_key("solver") {
        old_keys.push("solver".into());
    }
    for old in old_keys {
        let Some(value) = take(table, &old) else {
            continue;
        };
        let new = new_key(&old, scheme).expect("a key of the previous release");
        if get(table, &new).is_some() {
            return Err(CaseError::Invalid(InvalidValue::new(
                &old,
                value,
                format!("given as {new} too: {old} is its name in the previous release; keep one"),
            )));
        }
        super::overrides::insert(table, &new, value).map_err(|reason| CaseError::Override {
            text: old.clone(),
            reason,
        })?;
        warnings.push(moved(&old, &new));
    }
    // The emptied `[solver]` goes with its keys.
    if matches!(table.get("solver"), Some(toml::Value::Table(t)) if t.is_empty()) {
        table.remove("solver");
    }
    Ok(warnings)
}

fn get<'t>(table: &'t toml::Table, key: &str) -> Option<&'t toml::Value> {
    let mut parts = key.split('.');
    let mut value = table.get(parts.next()?)?;
    for part in parts {
        value = value.as_table()?.get(part)?;
    }
    Some(value)
}

/// Removes the dotted `key` from `table`, returning its value.
fn take(table: &mut toml::Table, key: &str) -> Option<toml::Value> {
    match key.split_once('.') {
        None => table.remove(key),
        Some((head, rest)) => take(table.get_mut(head)?.as_table_mut()?, rest),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_old_key_has_its_new_place() {
        assert_eq!(
            new_key("time.viscosity", SchemeKind::Isph).as_deref(),
            Some("isph.viscous_step")
        );
        assert_eq!(
            new_key("solver.pc", SchemeKind::Isph).as_deref(),
            Some("isph.pressure_solver.pc")
        );
        assert_eq!(
            new_key("solver.pc", SchemeKind::Wcsph).as_deref(),
            Some("wcsph.balanced_start_solver.pc")
        );
        assert_eq!(new_key("solvers.pc", SchemeKind::Isph), None);
        assert_eq!(new_key("time.cfl", SchemeKind::Isph), None);
    }

    #[test]
    fn a_file_of_the_previous_release_is_upgraded_with_one_line_per_key() {
        let mut table: toml::Table = toml::from_str(
            "[time]\nend = 1.0\nviscosity = \"implicit\"\n[solver]\npc = \"hypre\"\nrtol = 1e-8\n",
        )
        .unwrap();
        let warnings = upgrade(&mut table, SchemeKind::Isph).unwrap();
        assert_eq!(
            warnings,
            [
                "time.viscosity is now isph.viscous_step",
                "solver.pc is now isph.pressure_solver.pc",
                "solver.rtol is now isph.pressure_solver.rtol"
            ]
        );
        assert_eq!(
            get(&table, "isph.pressure_solver.pc").and_then(|v| v.as_str()),
            Some("hypre")
        );
        assert!(table.get("solver").is_none() && get(&table, "time.viscosity").is_none());
        assert_eq!(
            get(&table, "time.end").and_then(|v| v.as_float()),
            Some(1.0)
        );
    }

    #[test]
    fn a_key_under_both_names_is_refused() {
        let mut table: toml::Table =
            toml::from_str("[sph]\ngradient = \"corrected\"\n[isph]\ngradient = \"difference\"\n")
                .unwrap();
        let error = upgrade(&mut table, SchemeKind::Isph)
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("`sph.gradient`") && error.contains("isph.gradient too"),
            "{error}"
        );
    }
}
