//! The include step, shared by `build.rs` and the naga test so both see the
//! same source.
//!
//! A line `// #include "name.wgsl"` is replaced by `wgsl/include/name.wgsl`,
//! itself expanded, between `// >>> include/name.wgsl` and
//! `// <<< include/name.wgsl` marker lines so a naga error can be traced to
//! its file. Each file goes in once, at its first include (a later include of
//! it becomes a comment), so an include may name what it needs without
//! clashing with the kernel naming it too. Being a comment, the directive
//! leaves the raw file valid WGSL for editors.

/// The folder inside `wgsl/` that include names resolve in.
pub const INCLUDE_DIR: &str = "include";

/// `src`, the text of `file`, with every include expanded. `read` returns
/// the text of an include file by name, or why it cannot.
pub fn expand(file: &str, src: &str, read: &mut dyn FnMut(&str) -> Result<String, String>) -> Result<String, String> {
    let mut out = String::with_capacity(src.len());
    expand_into(file, src, read, &mut vec![file.to_string()], &mut Vec::new(), &mut out)?;
    Ok(out)
}

/// The include name of a directive line, `None` for any other line.
pub fn directive(line: &str) -> Option<Result<&str, String>> {
    let rest = line.trim().strip_prefix("//")?.trim_start().strip_prefix("#include")?.trim();
    let name = rest.strip_prefix('"').and_then(|r| r.strip_suffix('"'));
    Some(match name {
        Some(n) if !n.is_empty() && !n.contains(['/', '\\', '"']) && n.ends_with(".wgsl") => Ok(n),
        _ => Err(format!("malformed include `{}`: want `// #include \"name.wgsl\"`", line.trim())),
    })
}

fn expand_into(
    file: &str,
    src: &str,
    read: &mut dyn FnMut(&str) -> Result<String, String>,
    stack: &mut Vec<String>,
    done: &mut Vec<String>,
    out: &mut String,
) -> Result<(), String> {
    for (i, line) in src.lines().enumerate() {
        let Some(name) = directive(line) else {
            out.push_str(line);
            out.push('\n');
            continue;
        };
        let at = format!("{file}:{}", i + 1);
        let name = name.map_err(|e| format!("{at}: {e}"))?;
        let path = format!("{INCLUDE_DIR}/{name}");
        if stack.contains(&path) {
            return Err(format!("{at}: include cycle: {} -> {path}", stack.join(" -> ")));
        }
        if done.contains(&path) {
            out.push_str(&format!("// {path} is already included above\n"));
            continue;
        }
        let text = read(name).map_err(|e| format!("{at}: include \"{name}\": {e}"))?;
        out.push_str(&format!("// >>> {path}\n"));
        stack.push(path.clone());
        expand_into(&path, &text, read, stack, done, out)?;
        stack.pop();
        out.push_str(&format!("// <<< {path}\n"));
        done.push(path);
    }
    Ok(())
}
