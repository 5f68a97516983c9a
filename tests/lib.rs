//! The reference table the small-scene checks compare with: `quantity,value,rel_tolerance`
//! rows in `reference/small_scene.csv`. `HGBENCH_BLESS=1 make test` rewrites it from the
//! current build (after a deliberate change to the physics or the networks: say why in the
//! commit).

use std::path::Path;

#[derive(Debug, Clone, PartialEq)]
pub struct Quantity {
    pub name: String,
    pub value: f64,
    /// Allowed |measured - reference| / max(|reference|, 1e-12).
    pub rel_tolerance: f64,
}

pub fn read_reference(path: &Path) -> Result<Vec<Quantity>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let bad = || {
            format!(
                "{}:{}: expected quantity,value,rel_tolerance, got {line:?}",
                path.display(),
                i + 1
            )
        };
        if f.len() != 3 {
            return Err(bad());
        }
        out.push(Quantity {
            name: f[0].to_string(),
            value: f[1].parse().map_err(|_| bad())?,
            rel_tolerance: f[2].parse().map_err(|_| bad())?,
        });
    }
    Ok(out)
}

pub fn write_reference(path: &Path, quantities: &[Quantity]) -> std::io::Result<()> {
    let mut s = String::from("quantity,value,rel_tolerance\n");
    for q in quantities {
        s += &format!("{},{:e},{}\n", q.name, q.value, q.rel_tolerance);
    }
    std::fs::write(path, s)
}

/// The lines of every measured quantity outside its tolerance (or missing from the reference).
pub fn compare(measured: &[Quantity], reference: &[Quantity]) -> Vec<String> {
    let mut bad = Vec::new();
    for m in measured {
        match reference.iter().find(|r| r.name == m.name) {
            None => bad.push(format!(
                "{}: {:e} measured, not in the reference table",
                m.name, m.value
            )),
            Some(r) => {
                let rel = (m.value - r.value).abs() / r.value.abs().max(1e-12);
                // NaN fails too: only a finite difference within the tolerance passes.
                if rel.is_nan() || rel > r.rel_tolerance {
                    bad.push(format!(
                        "{}: {:e} measured, reference {:e} (relative difference {rel:.2e} > {:e})",
                        m.name, m.value, r.value, r.rel_tolerance
                    ));
                }
            }
        }
    }
    bad
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_outside_its_tolerance_or_missing_is_reported_and_one_inside_is_not() {
        let q = |name: &str, value: f64, tol: f64| Quantity {
            name: name.into(),
            value,
            rel_tolerance: tol,
        };
        let reference = [q("a", 1.0, 0.01), q("b", 2.0, 0.0)];
        assert!(compare(&[q("a", 1.005, 0.0), q("b", 2.0, 0.0)], &reference).is_empty());
        let bad = compare(&[q("a", 1.02, 0.0), q("c", 3.0, 0.0)], &reference);
        assert_eq!(bad.len(), 2);
        assert!(bad[0].starts_with("a: ") && bad[1].contains("not in the reference"));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.csv");
        write_reference(&path, &reference).unwrap();
        assert_eq!(read_reference(&path).unwrap(), reference.to_vec());
        std::fs::write(&path, "quantity,value,rel_tolerance\na,x,1\n").unwrap();
        assert!(read_reference(&path).unwrap_err().contains("r.csv:2"));
    }
}
