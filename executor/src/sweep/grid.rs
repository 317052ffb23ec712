//! The grid of a sweep: `--vary KEY=VALUES` parsed, their product, and each point's
//! scenario text (the base document with the point's values and a seed set), handed to the
//! model's own parser.

use crate::exit::BadInput;

/// One `--vary`: a dotted key of the scenario and the values it takes.
#[derive(Clone, Debug, PartialEq)]
pub struct Vary {
    pub key: String,
    pub values: Vec<toml::Value>,
}

/// The largest number of values one `--vary` range may give.
const MAX_RANGE_VALUES: usize = 100_000;

/// A `--vary` refused, as bad input naming the flag, the value and the fix.
fn refuse(arg: &str, why: &str) -> BadInput {
    BadInput(format!(
        "--vary {arg}: {why}; give KEY=VALUES, VALUES a list (0,0.05,0.1; TOML strings and arrays, e.g. gains.k=[0.8,0.7],[0.5,0.5]) or a range LO..HI:STEP (0..0.3:0.05)"
    ))
}

impl std::str::FromStr for Vary {
    type Err = BadInput;

    /// `KEY=VALUES`: a list or an inclusive range `LO..HI:STEP`.
    fn from_str(arg: &str) -> Result<Vary, BadInput> {
        let Some((key, values)) = arg.split_once('=') else {
            return Err(refuse(arg, "no `=` between the key and its values"));
        };
        let key = key.trim();
        let valid_part = |p: &str| {
            !p.is_empty()
                && p.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        };
        if !key.split('.').all(valid_part) {
            return Err(refuse(
                arg,
                &format!(
                    "key {key:?} is not a dotted path of the scenario's keys (e.g. network.loss)"
                ),
            ));
        }
        let values = match range(values).map_err(|why| refuse(arg, &why))? {
            Some(r) => r,
            None => list(values).map_err(|why| refuse(arg, &why))?,
        };
        Ok(Vary {
            key: key.to_string(),
            values,
        })
    }
}

/// The digits after the decimal point of a number as written (`0.05` has 2).
fn decimals(s: &str) -> usize {
    s.split_once('.').map_or(0, |(_, d)| d.len())
}

/// `LO..HI:STEP`, every value from LO to HI (both kept exactly) by STEP, rounded to the
/// decimals of the numbers as written; integers when all three are. None: not a range.
fn range(text: &str) -> Result<Option<Vec<toml::Value>>, String> {
    let Some((lo, rest)) = text.split_once("..") else {
        return Ok(None);
    };
    let Some((hi, step)) = rest.split_once(':') else {
        return Err(format!("range {text:?} has no :STEP (e.g. {lo}..{rest}:1)"));
    };
    let (lo, hi, step) = (lo.trim(), hi.trim(), step.trim());
    let number = |s: &str| {
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{s:?} in range {text:?} is not a number"))
    };
    let (l, h, st) = (number(lo)?, number(hi)?, number(step)?);
    if st <= 0.0 {
        return Err(format!("the step {step} is not above 0"));
    }
    if h < l {
        return Err(format!(
            "the range ends ({hi}) below where it starts ({lo})"
        ));
    }
    let count = ((h - l) / st * (1.0 + 1e-9)).floor() as usize;
    if count >= MAX_RANGE_VALUES {
        return Err(format!(
            "{} values; at most {MAX_RANGE_VALUES}: take a larger step",
            count + 1
        ));
    }
    let integers = [lo, hi, step].iter().all(|s| s.parse::<i64>().is_ok());
    let scale = 10f64.powi(decimals(lo).max(decimals(hi)).max(decimals(step)) as i32);
    let mut values: Vec<f64> = (0..=count)
        .map(|i| ((l + i as f64 * st) * scale).round() / scale)
        .collect();
    // The end is kept exactly: the last step either lands on it or it is added.
    match values.last_mut() {
        Some(last) if (*last - h).abs() <= st * 1e-6 => *last = h,
        _ => values.push(h),
    }
    values[0] = l;
    Ok(Some(
        values
            .into_iter()
            .map(|v| {
                if integers {
                    toml::Value::Integer(v.round() as i64)
                } else {
                    toml::Value::Float(v)
                }
            })
            .collect(),
    ))
}

/// A list of TOML values separated by commas outside brackets, braces and quotes; a bare
/// word that is not TOML (`pipeline`) is a string.
fn list(text: &str) -> Result<Vec<toml::Value>, String> {
    let mut items = Vec::new();
    let (mut depth, mut quote, mut start) = (0i32, None::<char>, 0usize);
    for (i, c) in text.char_indices() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), _) => {}
            (None, '"' | '\'') => quote = Some(c),
            (None, '[' | '{') => depth += 1,
            (None, ']' | '}') => depth -= 1,
            (None, ',') if depth == 0 => {
                items.push(&text[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    items.push(&text[start..]);
    items.into_iter().map(str::trim).map(value).collect()
}

/// One value of a list: TOML, or a bare word as a string.
fn value(item: &str) -> Result<toml::Value, String> {
    if item.is_empty() {
        return Err("an empty value in the list".into());
    }
    if let Ok(mut t) = toml::from_str::<toml::Table>(&format!("v = {item}"))
        && let Some(v) = t.remove("v")
    {
        return Ok(v);
    }
    let bare = item
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || "_-.:/".contains(c));
    if bare {
        Ok(toml::Value::String(item.to_string()))
    } else {
        Err(format!(
            "{item:?} is not a TOML value (quote a string: '\"text\"', close an array: [1, 2])"
        ))
    }
}

/// Every combination of the values, the first `--vary` slowest: one `Vec` of values (in
/// the order of `varies`) per point.
pub fn points(varies: &[Vary]) -> Vec<Vec<toml::Value>> {
    varies.iter().fold(vec![Vec::new()], |acc, v| {
        acc.iter()
            .flat_map(|p| {
                v.values.iter().map(move |x| {
                    let mut q = p.clone();
                    q.push(x.clone());
                    q
                })
            })
            .collect()
    })
}

/// Sets the dotted `key` of `doc` to `value`, making the tables on the way; an error when
/// a part of the path is a value, not a table.
pub fn set(doc: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, path) = parts.split_last().expect("a key has a part");
    let mut table = doc;
    for (i, p) in path.iter().enumerate() {
        let entry = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        table = match entry {
            toml::Value::Table(t) => t,
            other => {
                return Err(format!(
                    "{} is {other}, not a table, so it has no key {}",
                    parts[..=i].join("."),
                    parts[i + 1..].join(".")
                ));
            }
        };
    }
    table.insert(last.to_string(), value);
    Ok(())
}

/// Whether the dotted `key` is in `doc`.
pub fn has(doc: &toml::Table, key: &str) -> bool {
    let mut table = doc;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, p) in parts.iter().enumerate() {
        match table.get(*p) {
            Some(toml::Value::Table(t)) if i + 1 < parts.len() => table = t,
            Some(_) if i + 1 == parts.len() => return true,
            _ => return false,
        }
    }
    false
}

/// The `n` seeds of a sweep from its master seed (splitmix64 of master + i): the same
/// master gives the same seeds, and every point runs the same ones. Below 2^48, so that
/// TOML and JSON hold them exactly.
pub fn seeds(master: u64, n: usize) -> Vec<u64> {
    (0..n as u64)
        .map(|i| {
            let mut z = master.wrapping_add((i + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            (z ^ (z >> 31)) & ((1 << 48) - 1)
        })
        .collect()
}

/// A value as the CSV and the messages show it (TOML syntax: strings quoted).
pub fn shown(v: &toml::Value) -> String {
    v.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use toml::Value::{Array, Float, Integer, String as Str};

    fn vary(s: &str) -> Vec<toml::Value> {
        s.parse::<Vary>().unwrap().values
    }

    #[test]
    fn a_list_takes_numbers_strings_and_arrays_in_toml_syntax() {
        assert_eq!(
            vary("network.loss=0,0.05,0.1"),
            [Integer(0), Float(0.05), Float(0.1)]
        );
        assert_eq!(
            vary("gains.k=[0.8,0.7],[0.5,0.5]"),
            [
                Array(vec![Float(0.8), Float(0.7)]),
                Array(vec![Float(0.5), Float(0.5)])
            ]
        );
        assert_eq!(
            vary("offsets.policy=\"pipeline\",spread"),
            [Str("pipeline".into()), Str("spread".into())]
        );
        assert_eq!(vary("s='a,b',\"c\""), [Str("a,b".into()), Str("c".into())]);
        assert_eq!(vary("M=3,5"), [Integer(3), Integer(5)]);
    }

    #[test]
    fn a_range_keeps_its_ends_and_rounds_to_the_steps_decimals() {
        assert_eq!(
            vary("network.loss=0..0.3:0.05"),
            [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3].map(Float)
        );
        // 0.1 * 3 is 0.30000000000000004 in binary; rounded to the step's one decimal.
        assert_eq!(vary("x=0..0.3:0.1"), [0.0, 0.1, 0.2, 0.3].map(Float));
        // An end the steps miss is kept.
        assert_eq!(vary("x=0..1:0.3"), [0.0, 0.3, 0.6, 0.9, 1.0].map(Float));
        assert_eq!(vary("M=5..10:1"), (5..=10).map(Integer).collect::<Vec<_>>());
        assert_eq!(vary("d=0..100:25"), [0, 25, 50, 75, 100].map(Integer));
        assert_eq!(vary("x=2..2:1"), [Integer(2)]);
    }

    #[test]
    fn a_bad_vary_names_the_value_and_the_fix() {
        for (arg, says) in [
            ("network.loss", "no `=`"),
            ("network..loss=1", "not a dotted path"),
            ("x=0..1", "no :STEP"),
            ("x=0..1:0", "not above 0"),
            ("x=1..0:0.1", "below where it starts"),
            ("x=a..1:0.1", "is not a number"),
            ("x=0..1e9:0.001", "take a larger step"),
            ("x=1,,2", "empty value"),
            ("x=[1,2", "not a TOML value"),
        ] {
            let e = arg.parse::<Vary>().unwrap_err().to_string();
            assert!(e.starts_with(&format!("--vary {arg}: ")), "{e}");
            assert!(e.contains(says), "{arg}: {e}");
            assert!(e.contains("LO..HI:STEP"), "{e}");
        }
    }

    #[test]
    fn the_grid_is_every_combination_the_first_key_slowest() {
        let v = [vary("a=1,2"), vary("b=x,y,z")];
        let varies: Vec<Vary> = ["a", "b"]
            .iter()
            .zip(v)
            .map(|(k, values)| Vary {
                key: k.to_string(),
                values,
            })
            .collect();
        let p = points(&varies);
        assert_eq!(p.len(), 6);
        assert_eq!(p[1], [Integer(1), Str("y".into())]);
        assert_eq!(p[3], [Integer(2), Str("x".into())]);
    }

    #[test]
    fn a_key_is_set_through_inline_tables_and_refused_through_a_value() {
        let mut doc: toml::Table =
            toml::from_str("M = 5\n[network]\ndelay = { kind = \"uniform\", max_ms = 100.0 }\n")
                .unwrap();
        set(&mut doc, "network.delay.max_ms", Float(20.0)).unwrap();
        assert_eq!(doc["network"]["delay"]["max_ms"], Float(20.0));
        assert!(has(&doc, "network.delay.max_ms") && !has(&doc, "network.loss"));
        let e = set(&mut doc, "M.x", Integer(1)).unwrap_err();
        assert!(e.contains("M is 5, not a table"), "{e}");
    }

    #[test]
    fn the_same_master_seed_gives_the_same_seeds() {
        assert_eq!(seeds(1, 5), seeds(1, 5));
        assert_eq!(seeds(1, 3), seeds(1, 5)[..3]);
        assert_ne!(seeds(1, 3), seeds(2, 3));
        let s = seeds(7, 100);
        let distinct: std::collections::BTreeSet<_> = s.iter().collect();
        assert_eq!(distinct.len(), 100);
        assert!(s.iter().all(|&x| x < 1 << 48));
    }
}
