//! The one config writer: a config's source text with values of its typed config written in,
//! its layout and comments kept (toml_edit), and a note on top. `identify --write`,
//! `calibrate --write` and `optimize --write` all write through it; the shell validates the
//! written file with the same loader that reads it.

use super::{param, BenchConfig, ConfigError, Location, Param, PARAMS};

/// What to write from the typed config into its text.
#[derive(Debug, Clone, Default)]
pub struct Written<'a> {
    /// Numeric keys of the table whose values are written.
    pub keys: &'a [&'a str],
    /// Whether the wedge table (`[wedge] x_m`, `slope`) is written too.
    pub wedge: bool,
    /// Significant digits of the written numbers (wedge knots: at most 6, slopes at most 9), so
    /// the file stays readable; 17 writes every f64 exactly.
    pub digits: i32,
    /// Comment lines (without `#`) put on top.
    pub note: &'a [String],
}

/// The comment lines (without `#`) above the written `[noise]` and `[detect]` tables: where the
/// numbers came from and how the thresholds follow from them.
#[derive(Debug, Clone, Copy, Default)]
pub struct TableNotes<'a> {
    pub noise: &'a [String],
    pub detect: &'a [String],
}

/// Rounds to `digits` significant digits.
pub fn round(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() || digits >= 17 {
        return v;
    }
    let scale = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    let r = (v * scale).round() / scale;
    if r.is_finite() {
        r
    } else {
        v
    }
}

fn error(cfg: &BenchConfig, field: &str, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        location: Location::File(cfg.origin.clone()),
        field: field.to_string(),
        message: message.into(),
    }
}

/// `cfg.text` with the values of `what` written from `cfg`.
pub fn write_text(cfg: &BenchConfig, what: &Written<'_>) -> Result<String, ConfigError> {
    write_text_and_tables(cfg, what, None)
}

/// [`write_text`], and with `tables` the `[noise]` and `[detect]` tables of `cfg` (it must have
/// both), each written afresh under its comment: in an earlier table's place, else at the end.
pub fn write_text_and_tables(
    cfg: &BenchConfig,
    what: &Written<'_>,
    tables: Option<&TableNotes<'_>>,
) -> Result<String, ConfigError> {
    let mut doc: toml_edit::DocumentMut = cfg
        .text
        .parse()
        .map_err(|e: toml_edit::TomlError| error(cfg, "", format!("not TOML: {e}")))?;
    let mut values: Vec<(&str, toml_edit::Value)> = Vec::new();
    for &key in what.keys {
        let p = param(key).ok_or_else(|| error(cfg, key, "not a numeric key of a bench config"))?;
        let v = p.get(cfg);
        values.push((p.key, number(p, v, what.digits)));
    }
    if what.wedge {
        let array = |vals: &[f64], digits: i32| {
            let mut a = toml_edit::Array::new();
            for &v in vals {
                a.push(round(v, digits));
            }
            toml_edit::Value::Array(a)
        };
        let w = &cfg.launcher.wedge;
        values.push(("wedge.x_m", array(w.knots_m(), what.digits.min(6))));
        values.push(("wedge.slope", array(w.slopes(), what.digits.min(9))));
    }
    for (path, mut v) in values {
        let mut item = doc.as_item_mut();
        for part in path.split('.') {
            item = item
                .get_mut(part)
                .ok_or_else(|| error(cfg, path, "no such key in the config's text"))?;
        }
        if let Some(old) = item.as_value() {
            *v.decor_mut() = old.decor().clone();
        }
        *item = toml_edit::Item::Value(v);
    }
    if let Some(notes) = tables {
        if cfg.bench.noise.is_none() || cfg.bench.detect.is_none() {
            return Err(error(cfg, "noise", "no noise model and thresholds to write"));
        }
        for (name, note) in [("noise", notes.noise), ("detect", notes.detect)] {
            // A table written afresh (an earlier one replaced whole): its comment must say where
            // these numbers came from, not the earlier ones.
            let mut table = toml_edit::Table::new();
            for p in PARAMS.iter().filter(|p| p.table == Some(name)) {
                let key = p.key.rsplit('.').next().unwrap_or(p.key);
                table.insert(key, toml_edit::Item::Value(number(p, p.get(cfg), what.digits)));
            }
            if let Some(profile) = cfg
                .bench
                .noise
                .as_ref()
                .and_then(|n| n.profile.as_ref())
                .filter(|_| name == "noise")
            {
                table.insert("profile", toml_edit::Item::Table(profile_table(profile, what.digits)));
            }
            let mut prefix = String::from("\n");
            for l in note.iter().flat_map(|l| l.lines()) {
                prefix.push_str("# ");
                prefix.push_str(l);
                prefix.push('\n');
            }
            table.decor_mut().set_prefix(prefix);
            let position = doc.get(name).and_then(|t| t.as_table()).and_then(|t| t.position());
            if let Some(pos) = position {
                table.set_position(Some(pos));
            }
            doc.insert(name, toml_edit::Item::Table(table));
        }
    }
    let mut out = String::new();
    for line in what.note {
        // A note line is one comment line, whatever it holds.
        for l in line.lines() {
            out.push_str("# ");
            out.push_str(l);
            out.push('\n');
        }
    }
    out.push_str(&doc.to_string());
    Ok(out)
}

/// `[noise.profile]`: its travel and each channel's bins (names as `config::raw` reads them).
fn profile_table(p: &crate::bench::noise::ResidualProfile, digits: i32) -> toml_edit::Table {
    let mut t = toml_edit::Table::new();
    t.insert("end_m", toml_edit::value(round(p.end_m, digits)));
    let names = [
        "velocity_mps",
        "acceleration_mps2",
        "pressure_pa",
        "mechanical_mps",
        "uav_accel_mps2",
    ];
    for (name, bins) in names.iter().zip(&p.mean) {
        let mut a = toml_edit::Array::new();
        for &v in bins {
            a.push(round(v, digits.min(6)));
        }
        t.insert(name, toml_edit::value(a));
    }
    t
}

/// A key's value as the file writes it: a whole number as an integer, any other rounded.
fn number(p: &Param, v: f64, digits: i32) -> toml_edit::Value {
    if p.whole {
        toml_edit::Value::from(v as i64)
    } else {
        toml_edit::Value::from(round(v, digits))
    }
}

/// `text` with `[bus] dbc` set to `path` (a written config in another directory must still find
/// its DBC; the path is relative to the written file). Text without `[bus] dbc` is returned as is.
pub fn with_dbc_path(text: &str, path: &str) -> Result<String, toml_edit::TomlError> {
    let mut doc: toml_edit::DocumentMut = text.parse()?;
    if let Some(slot) = doc.get_mut("bus").and_then(|b| b.get_mut("dbc")) {
        if slot.is_value() {
            let mut v = toml_edit::Value::from(path);
            if let Some(old) = slot.as_value() {
                *v.decor_mut() = old.decor().clone();
            }
            *slot = toml_edit::Item::Value(v);
        }
    }
    Ok(doc.to_string())
}

/// The `[bus] dbc` path as the text writes it, if any.
pub fn dbc_path(text: &str) -> Option<String> {
    let doc: toml_edit::DocumentMut = text.parse().ok()?;
    doc.get("bus")?.get("dbc")?.as_str().map(str::to_string)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{self, PARAMS};
    use proptest::prelude::*;

    #[test]
    fn written_text_keeps_comments_and_parses_to_the_values() {
        let base = config::reference();
        let cfg = base.with(&[("cylinder.efficiency", 0.8234567891)]).unwrap();
        let note = ["fitted by a test".to_string()];
        let text = write_text(
            &cfg,
            &Written {
                keys: &["cylinder.efficiency"],
                digits: 6,
                note: &note,
                ..Written::default()
            },
        )
        .unwrap();
        assert!(text.starts_with("# fitted by a test\n"));
        assert!(text.contains("# piston efficiency μ (seals, leakage)"), "comment kept");
        let c = config::parse("written", &text, &[]).unwrap();
        assert_eq!(c.launcher.cylinder.efficiency, 0.823457);
        assert_eq!(c.launcher.friction, base.launcher.friction, "nothing else changed");
    }

    #[test]
    fn the_wedge_is_written_when_asked() {
        let mut cfg = config::reference();
        let w = cfg.launcher.wedge.clone();
        let slopes: Vec<f64> = w.slopes().iter().map(|s| 1.5 * s).collect();
        cfg.launcher.wedge = crate::model::WedgeProfile::new(w.knots_m(), &slopes).unwrap();
        let unchanged = write_text(
            &cfg,
            &Written {
                digits: 9,
                ..Written::default()
            },
        )
        .unwrap();
        assert_eq!(config::parse("w", &unchanged, &[]).unwrap().launcher.wedge, w);
        let text = write_text(
            &cfg,
            &Written {
                wedge: true,
                digits: 9,
                ..Written::default()
            },
        )
        .unwrap();
        let back = config::parse("w", &text, &[]).unwrap().launcher.wedge;
        assert!(back
            .slopes()
            .iter()
            .zip(&slopes)
            .all(|(a, b)| (a - b).abs() < 1e-8 * b.max(1e-3)));
        assert_eq!(back.knots_m(), w.knots_m());
    }

    #[test]
    fn a_dbc_path_is_replaced_in_place() {
        let text = "[bus]\ndbc = \"a.dbc\"   # the launcher's\nfd = false\n";
        let t = with_dbc_path(text, "../kestrel/a.dbc").unwrap();
        assert_eq!(dbc_path(&t).as_deref(), Some("../kestrel/a.dbc"));
        assert!(t.contains("# the launcher's"), "{t}");
        assert_eq!(
            with_dbc_path("[uav]\nmass_kg = 1.0\n", "x").unwrap(),
            "[uav]\nmass_kg = 1.0\n"
        );
    }

    /// The reference with a `[noise]` and a `[detect]` table (every key: 1, ρ₁ 0.5, 3 firings,
    /// a false-alarm rate of 1e-3).
    fn with_tables() -> BenchConfig {
        let mut text = config::REFERENCE_TOML.to_string();
        for name in ["noise", "detect"] {
            text.push_str(&format!("\n[{name}]\n"));
            for p in PARAMS.iter().filter(|p| p.table == Some(name)) {
                let v = if p.key.ends_with("rho1") {
                    "0.5"
                } else if p.whole {
                    "3"
                } else if p.key.ends_with("false_alarm_per_firing") {
                    "1e-3"
                } else {
                    "1.0"
                };
                text.push_str(&format!("{} = {v}\n", p.key.rsplit('.').next().unwrap()));
            }
        }
        config::parse("tables.toml", &text, &[]).unwrap()
    }

    #[test]
    fn the_optional_tables_parse_and_a_detect_table_alone_is_refused() {
        let base = config::reference();
        assert!(base.bench.noise.is_none() && base.bench.detect.is_none());
        let c = with_tables();
        let n = c.bench.noise.unwrap();
        assert_eq!(
            (n.velocity.sigma, n.velocity.rho1, n.launch_velocity.firings),
            (1.0, 0.5, 3)
        );
        // The file's thresholds, not a derivation's.
        let d = c.bench.detect.unwrap();
        assert_eq!(
            (
                d.false_alarm_per_firing,
                d.cusum_velocity.k,
                d.cusum_uav_accel.h,
                d.end_z
            ),
            (1e-3, 1.0, 1.0, 1.0)
        );
        // [noise] without [detect]: the default rate's thresholds.
        let start = c.text.find("\n[detect]").unwrap();
        let noise_only = config::parse("n.toml", &c.text[..start], &[]).unwrap();
        let derived =
            crate::bench::detect::DetectorSettings::derive(&n, crate::bench::detect::DEFAULT_FALSE_ALARM_PER_FIRING);
        assert_eq!(noise_only.bench.detect, Some(derived));
        // [detect] without [noise]: refused at its line.
        let (a, b) = (c.text.find("\n[noise]").unwrap(), start);
        let detect_only = format!("{}{}", &c.text[..a], &c.text[b..]);
        let e = config::parse("d.toml", &detect_only, &[]).unwrap_err();
        assert_eq!(e.field(), Some("detect"), "{e}");
        let line = detect_only.lines().position(|l| l == "[detect]").unwrap() + 1;
        assert!(e.to_string().starts_with(&format!("d.toml:{line}: detect: ")), "{e}");
        assert!(e.to_string().contains("[noise]"), "{e}");
        // A [noise] table missing a key names it; a bad value names its line and range.
        let e = config::parse("m.toml", &c.text.replace("velocity_rho1 = 0.5\n", ""), &[]).unwrap_err();
        assert_eq!(e.field(), Some("noise.velocity_rho1"), "{e}");
        let bad = c.text.replace("pressure_sigma_pa = 1.0", "pressure_sigma_pa = -1.0");
        let e = config::parse("b.toml", &bad, &[]).unwrap_err().to_string();
        assert!(
            e.contains("noise.pressure_sigma_pa: -1 is out of range: allowed is [0, 1000000000] Pa"),
            "{e}"
        );
        // `with` changes a key of a table the config has, and refuses one it has not.
        assert_eq!(
            c.with(&[("noise.velocity_sigma_mps", 0.02)])
                .unwrap()
                .bench
                .noise
                .unwrap()
                .velocity
                .sigma,
            0.02
        );
        let e = base
            .with(&[("noise.velocity_sigma_mps", 0.02)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no [noise] table"), "{e}");
    }

    #[test]
    fn written_tables_replace_earlier_ones_with_their_comment() {
        let c = with_tables().with(&[("noise.velocity_sigma_mps", 0.0123)]).unwrap();
        let notes = TableNotes {
            noise: &["from the fitted trials".to_string()],
            detect: &["for 1e-3 per firing".to_string()],
        };
        let what = Written {
            digits: 6,
            ..Written::default()
        };
        let text = write_text_and_tables(&c, &what, Some(&notes)).unwrap();
        assert_eq!(text.matches("[noise]").count(), 1, "{text}");
        assert!(text.contains("# from the fitted trials\n[noise]\n"), "{text}");
        assert!(text.contains("# for 1e-3 per firing\n[detect]\n"), "{text}");
        assert!(
            text.contains("velocity_n_eff = 1.0") && text.contains("launch_velocity_firings = 3\n"),
            "{text}"
        );
        let back = config::parse("w", &text, &[]).unwrap();
        assert_eq!(back.bench.noise, c.bench.noise);
        // Without a noise model there is nothing to write.
        assert!(write_text_and_tables(&config::reference(), &what, Some(&notes)).is_err());
    }

    proptest! {
        /// The optional tables: any values through `with`, written (afresh into a config without
        /// them, and over earlier ones), parse back to the same typed config.
        #[test]
        fn noise_and_detect_round_trip_through_with_and_the_writer(u in proptest::collection::vec(0.0..=1.0f64, 39)) {
            let rows: Vec<&Param> = PARAMS.iter().filter(|p| p.table.is_some()).collect();
            prop_assert_eq!(rows.len(), u.len());
            let changes: Vec<(&str, f64)> = rows.iter().zip(&u).map(|(p, &u)| {
                let (lo, hi) = p.range.search_bounds();
                let hi = hi.min(lo.abs().max(1.0) * 1e6);
                let v = lo + u * (hi - lo);
                (p.key, if p.whole { v.round() } else { v })
            }).collect();
            let changed = with_tables().with(&changes).unwrap();
            for (p, (_, v)) in rows.iter().zip(&changes) {
                prop_assert_eq!(p.get(&changed), *v, "{}", p.key);
            }
            let mut fresh = config::reference();
            fresh.bench.noise = changed.bench.noise;
            fresh.bench.detect = changed.bench.detect;
            let notes = TableNotes { noise: &["n".to_string()], detect: &["d".to_string()] };
            let what = Written { digits: 17, ..Written::default() };
            for cfg in [&changed, &fresh] {
                let text = write_text_and_tables(cfg, &what, Some(&notes)).unwrap();
                let back = config::parse("written", &text, &[]).unwrap();
                prop_assert_eq!(back.bench.noise, changed.bench.noise);
                prop_assert_eq!(back.bench.detect, changed.bench.detect);
                prop_assert_eq!(&back.launcher, &changed.launcher);
            }
        }

        /// Every key of the table: a value anywhere in its range goes through `with` to the
        /// typed config and back, and through the writer to a file that parses to it.
        #[test]
        fn every_key_round_trips_through_with_and_the_writer(index in 0..PARAMS.len(), u in 0.0..=1.0f64) {
            let p = &PARAMS[index];
            let (lo, hi) = p.range.search_bounds();
            // Keep clear of a range's huge ends, which no launcher has (1e10 N/m).
            let hi = hi.min(lo.abs().max(1.0) * 1e6);
            let mut v = lo + u * (hi - lo);
            if p.whole {
                v = v.round();
            }
            let base = with_tables();
            let changed = base.with(&[(p.key, v)]).unwrap();
            // The twin reads a rail below the horizontal as level.
            let expect = if p.key == "environment.launch_angle_deg" { v.max(0.0) } else { v };
            let tol = 1e-12 * expect.abs().max(1e-300);
            prop_assert!((p.get(&changed) - expect).abs() <= tol, "{}: {} vs {}", p.key, p.get(&changed), expect);
            let text = write_text(&changed, &Written { keys: &[p.key], digits: 17, ..Written::default() }).unwrap();
            let back = config::parse("written", &text, &[]).unwrap();
            prop_assert!((p.get(&back) - expect).abs() <= tol, "{}: written {} vs {}", p.key, p.get(&back), expect);
            // Only that key changed.
            for q in PARAMS.iter().filter(|q| q.key != p.key) {
                prop_assert_eq!(q.get(&back), q.get(&base), "{} changed writing {}", q.key, p.key);
            }
        }

        #[test]
        fn a_value_outside_its_range_is_refused_by_with(index in 0..PARAMS.len(), far in 1.0e3..1.0e12f64) {
            let p = &PARAMS[index];
            let base = with_tables();
            for v in [p.range.hi + far.max(p.range.hi.abs()), p.range.lo - far, f64::NAN, f64::INFINITY] {
                let e = base.with(&[(p.key, v)]).unwrap_err();
                prop_assert_eq!(e.field(), Some(p.key));
                prop_assert!(e.to_string().contains("allowed is"), "{}", e);
            }
        }
    }

    #[test]
    fn no_typed_number_is_left_unset_by_the_table() {
        // The parser starts from NaN: a field that no row sets would show here.
        let shown = format!("{:?}", config::reference());
        assert!(!shown.contains("NaN"), "{shown}");
        let shown = format!("{:?}", with_tables());
        assert!(!shown.contains("NaN"), "{shown}");
    }

    #[test]
    fn a_residual_profile_round_trips_and_a_bad_one_is_refused_at_its_line() {
        use crate::bench::noise::{ResidualProfile, PROFILE_BINS};
        let mut c = with_tables();
        let mut mean = [[0.0; PROFILE_BINS]; 5];
        for (k, ch) in mean.iter_mut().enumerate() {
            for (b, v) in ch.iter_mut().enumerate() {
                *v = (k as f64 + 1.0) * (b as f64 - 10.5) * 0.001;
            }
        }
        let profile = ResidualProfile { end_m: 1.25, mean };
        c.bench.noise.as_mut().unwrap().profile = Some(profile);
        let notes = TableNotes {
            noise: &["n".into()],
            detect: &["d".into()],
        };
        let what = Written {
            keys: &[],
            wedge: false,
            digits: 17,
            note: &[],
        };
        let text = write_text_and_tables(&c, &what, Some(&notes)).unwrap();
        assert!(text.contains("[noise.profile]"), "{text}");
        let back = config::parse("p.toml", &text, &[])
            .unwrap()
            .bench
            .noise
            .unwrap()
            .profile
            .unwrap();
        assert_eq!(back.end_m, profile.end_m);
        // Bins written to six significant digits.
        for (a, b) in back.mean.iter().flatten().zip(profile.mean.iter().flatten()) {
            assert!((a - b).abs() <= 1e-6 * b.abs(), "{a} vs {b}");
        }
        // Without it: None, as before.
        assert_eq!(with_tables().bench.noise.unwrap().profile, None);
        // A profile with a bin short names the array and its line.
        let short = text.replacen("velocity_mps = [", "velocity_mps = [0.5, ", 1);
        let e = config::parse("s.toml", &short, &[]).unwrap_err();
        assert_eq!(e.field(), Some("noise.profile.velocity_mps"), "{e}");
        assert!(e.to_string().contains("33 values"), "{e}");
        let line = short.lines().position(|l| l.starts_with("velocity_mps = [")).unwrap() + 1;
        assert!(e.to_string().starts_with(&format!("s.toml:{line}: ")), "{e}");
    }
}
