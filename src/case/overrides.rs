//! `--set KEY=VALUE`: a dotted key set in the case's table before it is read, VALUE read
//! as TOML (number, bool, string, array) or else as a bare string.
use super::CaseError;

/// Splits "a.b=value" into the dotted key and its value.
pub fn parse(text: &str) -> Result<(String, toml::Value), CaseError> {
    let fail = |reason: &str| CaseError::Override {
        text: text.into(),
        reason: reason.into(),
    };
    let (key, raw) = text
        .split_once('=')
        .ok_or_else(|| fail("expected KEY=VALUE"))?;
    let (key, raw) = (key.trim(), raw.trim());
    if key.split('.').any(str::is_empty) {
        return Err(fail("empty key"));
    }
    let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut parsed) => parsed.remove("v").expect("parsed"),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    Ok((key.to_string(), value))
}

/// Sets `table[dotted.key] = value`, creating tables on the way; the reason why not if a
/// part of the key is not a table.
pub fn insert(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut current = table;
    for part in &parts[..parts.len() - 1] {
        let entry = current
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = entry
            .as_table_mut()
            .ok_or_else(|| format!("`{part}` is not a table"))?;
    }
    current.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}
