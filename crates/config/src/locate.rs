//! Where a key is written in a config file, so that a value error names the file and the line
//! as a parse error does. The TOML parser's spans are gone once the file is deserialised into
//! the parameter structs; this finds the line again from the text (tables `[a.b]`, arrays of
//! tables `[[a.b]]` counted for `a.b[1].c`, dotted keys `a.b = ...`). Only for messages.

/// One segment of a dotted key: `friction[1]` is `("friction", Some(1))`.
fn segments(key: &str) -> Vec<(String, Option<usize>)> {
    key.split('.')
        .map(|s| match s.split_once('[') {
            Some((name, rest)) => (
                name.trim().trim_matches('"').to_string(),
                rest.trim_end_matches(']').parse().ok(),
            ),
            None => (s.trim().trim_matches('"').to_string(), None),
        })
        .collect()
}

/// Whether `written` (a path from the file) leads to `target`: same names, and an index where
/// both have one agrees.
fn leads_to(written: &[(String, Option<usize>)], target: &[(String, Option<usize>)]) -> bool {
    written.len() <= target.len()
        && written
            .iter()
            .zip(target)
            .all(|((wn, wi), (tn, ti))| wn == tn && (wi.is_none() || ti.is_none() || wi == ti))
}

/// The 1-based line of `text` where `key` (e.g. `controller.delta1`,
/// `plant.arm.friction[1].coulomb`) or the array or table holding it is written, if it is.
pub fn key_line(text: &str, key: &str) -> Option<usize> {
    let target = segments(key);
    let mut table: Vec<(String, Option<usize>)> = Vec::new();
    let mut counts: std::collections::HashMap<String, usize> = Default::default();
    let mut best: Option<(usize, usize)> = None; // (matched length, line)
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if let Some(h) = line.strip_prefix("[[") {
            let name = h.split("]]").next().unwrap_or("").trim().to_string();
            let n = counts.entry(name.clone()).or_insert(0);
            table = segments(&name);
            if let Some(last) = table.last_mut() {
                last.1 = Some(*n);
            }
            *n += 1;
        } else if let Some(h) = line.strip_prefix('[') {
            table = segments(h.split(']').next().unwrap_or(""));
        } else if let Some((k, _)) = line.split_once('=') {
            let mut path = table.clone();
            path.extend(segments(k));
            if leads_to(&path, &target) && best.is_none_or(|(len, _)| path.len() > len) {
                best = Some((path.len(), i + 1));
            }
            continue;
        } else {
            continue;
        }
        // A table header itself, e.g. `[plant.arm]` for a bad `plant.arm`.
        if table == target && best.is_none() {
            best = Some((table.len(), i + 1));
        }
    }
    best.map(|(_, line)| line)
}

#[cfg(test)]
mod tests {
    use super::key_line;

    #[test]
    fn finds_tables_dotted_keys_and_arrays_of_tables() {
        let text = "# c\n[controller.robust]\nk = 1\ndelta1 = 0.0\n[plant.arm]\nmass = [1, 2]\n\
                    [[plant.arm.friction]]\ncoulomb = 1\n[[plant.arm.friction]]\ncoulomb = -1\n\
                    [rt]\ntiming.period = 3\n";
        assert_eq!(key_line(text, "controller.robust.delta1"), Some(4));
        assert_eq!(key_line(text, "controller.robust.k"), Some(3));
        assert_eq!(key_line(text, "plant.arm.mass[1]"), Some(6));
        assert_eq!(key_line(text, "plant.arm.friction[1].coulomb"), Some(10));
        assert_eq!(key_line(text, "plant.arm.friction[0].coulomb"), Some(8));
        assert_eq!(key_line(text, "rt.timing.period"), Some(12));
        assert_eq!(key_line(text, "controller.robust.delta2"), None);
    }
}
