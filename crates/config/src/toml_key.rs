//! The dotted key of a TOML parse or type error (issue 24, item 6: a refusal names the key).
//! toml's message shows the offending line but not the table it is in: `controller_cpu = nan`
//! under `[rt]` is `rt.controller_cpu`. Derived from the error's span: the key before `=` on
//! that line and the last `[table]` header above it.

/// toml's message, prefixed with "`table.key`: " when the span points into a `key = value`
/// line.
pub(crate) fn message(text: &str, e: &toml::de::Error) -> String {
    match e.span().and_then(|s| key_at(text, s.start)) {
        Some(key) => format!("`{key}`: {e}"),
        None => e.to_string(),
    }
}

fn key_at(text: &str, offset: usize) -> Option<String> {
    let offset = offset.min(text.len());
    let head = text.get(..offset)?;
    let line_start = head.rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next()?;
    let leaf = line.split_once('=')?.0.trim().trim_matches('"');
    if leaf.is_empty() || leaf.starts_with('[') || leaf.starts_with('#') {
        return None;
    }
    let table = head[..line_start].lines().rev().find_map(|l| {
        let l = l.trim();
        l.strip_prefix('[').map(|t| {
            t.trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
        })
    });
    Some(match table {
        Some(t) if !t.is_empty() => format!("{t}.{leaf}"),
        _ => leaf.to_string(),
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_key_of_a_type_error_is_named_with_its_table() {
        let text = "[timing]\nperiod = 0.001\n[rt]\ncontroller_cpu = nan\n";
        let e = toml::from_str::<crate::Config>(text).unwrap_err();
        let m = super::message(text, &e);
        assert!(m.starts_with("`rt.controller_cpu`"), "{m}");
    }
}
