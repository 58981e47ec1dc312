//! Every format is checked by the tool that consumes it where that tool is
//! on the machine (gcc, g++, rustc, octave), and by parsing it back
//! otherwise. The gains used hold a distinct, awkward value in every slot
//! (0.1 + 0.2, 1e-300, the smallest subnormal, f64::MAX, -0.0, …) so a
//! value written to the wrong slot or with one bit lost fails a test.

use std::collections::BTreeMap;
use std::process::Command;

use super::meta::{Entry, entries};
use super::*;
use crate::control::gains::{Domain, PATHS};

fn in_domain(d: Domain, v: f64) -> bool {
    v.is_finite()
        && match d {
            Domain::Positive => v > 0.0,
            Domain::NonNegative => v >= 0.0,
            Domain::UnitInterval => v > 0.0 && v <= 1.0,
        }
}

/// Gains with a different awkward value in every slot.
fn tricky_gains() -> Gains {
    let mut pool = vec![
        0.0,
        -0.0,
        0.1 + 0.2,
        1e-300,
        12345.678901234567,
        f64::from_bits(1),
        f64::MAX,
        1e16,
        1e15,
        1e-5,
        1e-4,
        2.0 / 3.0,
        123456789012345680.0,
        5.0,
        0.1,
        1.0,
        f64::MIN_POSITIVE,
        f64::EPSILON,
        0.6,
    ];
    let mut s: u64 = 0x0123_4567_89AB_CDEF;
    while pool.len() < 200 {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        let v = f64::from_bits(s >> 1);
        if v.is_finite() {
            pool.push(v);
        }
    }
    let mut used: Vec<u64> = Vec::new();
    let mut g = Gains::paper();
    for p in PATHS.iter() {
        for slot in g.get_mut(p.section, p.name).unwrap() {
            let v = pool
                .iter()
                .map(|&v| match p.domain {
                    Domain::UnitInterval if v > 1.0 => 1.0 / v,
                    _ => v,
                })
                .find(|v| in_domain(p.domain, *v) && !used.contains(&v.to_bits()))
                .expect("pool has enough values");
            used.push(v.to_bits());
            *slot = v;
        }
    }
    g.validate().expect("tricky gains are valid");
    g
}

fn plain_provenance() -> Provenance {
    Provenance {
        objective: "hover-step".into(),
        controller: "iasmc".into(),
        optimizer: Some("nelder-mead".into()),
        seed: Some(987654321),
        cost: Some(0.0123456789),
        baseline_cost: Some(0.5),
        evaluations: Some(1200),
        quadtune_version: "9.8.7-prov".into(),
        created: Some("2025-01-02T03:04:05Z".into()),
        validation: Some("passed on 32 stress flights: tuned mean 1.0e-2".into()),
        pick: Some("knee of 31 front points: ise_pos=1e-1, tv_att=3e2".into()),
    }
}

/// Strings that break naive writers of every target syntax.
fn hostile_provenance() -> Provenance {
    Provenance {
        objective: "hover */ int pwned; /* \\\n#define QT_FPID_KP 1\r\u{202E}evil\u{2028}'\"??/ \\"
            .into(),
        controller: "ias\"mc' % %{\n%}\n# , ; `|*_ \u{0}nul".into(),
        optimizer: Some("nm\t\u{85}\u{FEFF}\u{7F}\u{9B} é 𝛼 ]]></x>".into()),
        seed: Some(u64::MAX),
        cost: Some(-1.5),
        baseline_cost: Some(f64::INFINITY),
        evaluations: Some(usize::MAX),
        quadtune_version: "0.1.0\\".into(),
        created: Some("*/".into()),
        validation: Some("FAILED */ \n# x".into()),
        // A trigraph `??/` ends the comment line: a backslash that would
        // splice the next line under -std=c99 (-Wtrigraphs in -Wall).
        pick: Some("*/ #define X \"'??/".into()),
    }
}

fn all_none() -> Provenance {
    Provenance::new("o", "c")
}

fn assert_same_bits(got: &Gains, want: &Gains, what: &str) {
    for (g, w) in entries(got).iter().zip(entries(want).iter()) {
        for (k, (a, b)) in g.values.iter().zip(w.values).enumerate() {
            assert_eq!(
                a.to_bits(),
                b.to_bits(),
                "{what}: {}[{k}] is {a:e}, want {b:e}",
                g.path.dotted()
            );
        }
    }
}

/// `("fpid.kp[0]", bits)` for every gain slot.
fn expected_bits(g: &Gains) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    for e in entries(g) {
        for (k, v) in e.values.iter().enumerate() {
            out.push((slot_name(&e, k), v.to_bits()));
        }
    }
    out
}

fn slot_name(e: &Entry, k: usize) -> String {
    if e.is_scalar() {
        e.path.dotted()
    } else {
        format!("{}[{k}]", e.path.dotted())
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn tool_exists(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

fn run(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("tool output is UTF-8")
}

// ----- Format -------------------------------------------------------------

#[test]
fn formats_have_distinct_names_and_parse_from_name_or_extension() {
    for (i, f) in Format::ALL.iter().enumerate() {
        for g in &Format::ALL[i + 1..] {
            assert_ne!(f.name(), g.name());
            assert_ne!(f.extension(), g.extension());
        }
        assert_eq!(f.name().parse::<Format>(), Ok(*f));
        assert_eq!(f.extension().parse::<Format>(), Ok(*f));
        assert_eq!(f.name().to_uppercase().parse::<Format>(), Ok(*f));
        assert_eq!(f.to_string(), f.name());
        assert!(!f.content_type().is_empty());
    }
    assert_eq!("yml".parse::<Format>(), Ok(Format::Yaml));
    assert_eq!("h".parse::<Format>(), Ok(Format::C));
    assert_eq!(Format::C.content_type(), "text/x-c; charset=utf-8");
}

#[test]
fn format_serialises_as_its_name() {
    assert_eq!(
        serde_json::to_string(&Format::Matlab).unwrap(),
        "\"matlab\""
    );
    assert_eq!(serde_json::from_str::<Format>("\"h\"").unwrap(), Format::C);
    let e = serde_json::from_str::<Format>("\"pdf\"")
        .unwrap_err()
        .to_string();
    assert!(e.contains("expected one of: json, toml"), "{e}");
}

#[test]
fn unknown_format_error_lists_every_name() {
    let e = "xlsx".parse::<Format>().unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("`xlsx`"), "{msg}");
    for f in Format::ALL {
        assert!(msg.contains(f.name()), "{msg} lacks {f}");
    }
}

// ----- every format ---------------------------------------------------------

#[test]
fn every_format_carries_its_provenance() {
    let p = plain_provenance();
    for f in Format::ALL {
        let text = export(&Gains::paper(), &p, f);
        for needle in [
            "hover-step",
            "iasmc",
            "nelder-mead",
            "987654321",
            "0.0123456789",
            "9.8.7-prov",
        ] {
            assert!(text.contains(needle), "{f} export lacks {needle}:\n{text}");
        }
    }
}

#[test]
fn exports_are_deterministic_and_end_with_a_newline() {
    let (g, p) = (tricky_gains(), hostile_provenance());
    for f in Format::ALL {
        let a = export(&g, &p, f);
        assert_eq!(a, export(&g, &p, f), "{f}");
        assert!(a.ends_with('\n') && !a.ends_with("\n\n"), "{f} ends badly");
    }
}

#[test]
fn invalid_gains_are_not_exported() {
    let mut g = Gains::paper();
    g.attitude.eps[1] = f64::NAN;
    let e = try_export(&g, &plain_provenance(), Format::C).unwrap_err();
    assert_eq!(e.field, "attitude.eps[1]");
    let caught = std::panic::catch_unwind(|| export(&g, &plain_provenance(), Format::Json));
    assert!(caught.is_err(), "export must refuse invalid gains");
}

#[test]
fn provenance_new_names_this_build() {
    let p = Provenance::new("obj", "smc");
    assert_eq!(p.quadtune_version, env!("CARGO_PKG_VERSION"));
    assert_eq!((p.seed, p.cost, p.optimizer), (None, None, None));
}

// ----- JSON, TOML, YAML -------------------------------------------------------

#[test]
fn json_reads_back_exactly_through_gains_from_json() {
    let g = tricky_gains();
    for p in [plain_provenance(), hostile_provenance(), all_none()] {
        let text = export(&g, &p, Format::Json);
        assert_same_bits(&Gains::from_json(&text).unwrap(), &g, "json");
        let file = parse(&text, Format::Json).unwrap();
        assert_same_bits(&file.gains, &g, "json parse");
        let mut want = p.clone();
        want.baseline_cost = want.baseline_cost.filter(|c| c.is_finite());
        assert_eq!(file.provenance, Some(want));
    }
    // The brief's examples, spelled as serde_json spells them.
    let mut g = Gains::paper();
    g.attitude.alpha = [0.1 + 0.2, 1e-300, 12345.678901234567];
    let text = export(&g, &plain_provenance(), Format::Json);
    assert!(
        text.contains("0.30000000000000004") && text.contains("1e-300"),
        "{text}"
    );
    assert_eq!(Gains::from_json(&text).unwrap(), g);
}

#[test]
fn json_puts_provenance_first_and_omits_unknown_fields() {
    let text = export(&Gains::paper(), &all_none(), Format::Json);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
    assert_eq!(keys.len(), 4);
    assert!(
        text.trim_start().starts_with("{\n  \"provenance\""),
        "{text}"
    );
    assert!(!text.contains("null") && !text.contains("seed"), "{text}");
}

#[test]
fn toml_reads_back_exactly_with_provenance() {
    let g = tricky_gains();
    for p in [plain_provenance(), hostile_provenance(), all_none()] {
        let text = export(&g, &p, Format::Toml);
        // A plain TOML parser accepts it as the gains file's structure.
        let table: toml::Table = toml::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        let keys: Vec<&String> = table.keys().collect();
        assert_eq!(keys, ["attitude", "filter", "fpid", "provenance"]);
        let file = parse(&text, Format::Toml).unwrap();
        assert_same_bits(&file.gains, &g, "toml");
        let mut want = p.clone();
        want.baseline_cost = want.baseline_cost.filter(|c| c.is_finite());
        assert_eq!(file.provenance, Some(want), "{text}");
    }
}

#[test]
fn toml_writes_u64_seeds_beyond_i64_as_strings() {
    let text = export(&Gains::paper(), &hostile_provenance(), Format::Toml);
    assert!(text.contains("seed = \"18446744073709551615\""), "{text}");
    let text = export(&Gains::paper(), &plain_provenance(), Format::Toml);
    assert!(text.contains("seed = 987654321\n"), "{text}");
}

#[test]
fn yaml_reads_back_exactly_with_provenance() {
    let g = tricky_gains();
    for p in [plain_provenance(), hostile_provenance(), all_none()] {
        let text = export(&g, &p, Format::Yaml);
        let value: serde_json::Value =
            serde_norway::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        let file = parse_value(value).unwrap();
        assert_same_bits(&file.gains, &g, "yaml");
        let mut want = p.clone();
        want.baseline_cost = want.baseline_cost.filter(|c| c.is_finite());
        assert_eq!(file.provenance, Some(want), "{text}");
    }
}

/// YAML 1.1 (PyYAML, ROS) reads a number without a dot, or with an
/// unsigned exponent, as a string; every gain must be a float there too.
#[test]
fn yaml_numbers_are_yaml_1_1_floats() {
    fn is_yaml11_float(s: &str) -> bool {
        // [-+]?([0-9][0-9_]*)?\.[0-9.]*([eE][-+][0-9]+)?
        let s = s.strip_prefix('-').unwrap_or(s);
        let (mantissa, exp) = match s.split_once(['e', 'E']) {
            Some((m, e)) => (m, Some(e)),
            None => (s, None),
        };
        let exp_ok = exp.is_none_or(|e| {
            (e.starts_with('+') || e.starts_with('-'))
                && e.len() > 1
                && e[1..].bytes().all(|b| b.is_ascii_digit())
        });
        let (int, frac) = match mantissa.split_once('.') {
            Some(parts) => parts,
            None => return false,
        };
        exp_ok
            && int.bytes().all(|b| b.is_ascii_digit())
            && frac.bytes().all(|b| b.is_ascii_digit())
    }
    let text = export(&tricky_gains(), &plain_provenance(), Format::Yaml);
    let mut checked = 0;
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let Some((_, rest)) = line.split_once(": ") else {
            continue;
        };
        let rest = rest.split("  #").next().unwrap();
        if line.starts_with("  ")
            && (rest.starts_with('[') || rest.starts_with(|c: char| c.is_ascii_digit()))
        {
            if line.contains("seed:") || line.contains("evaluations:") {
                continue;
            }
            for n in rest.trim_matches(['[', ']']).split(", ") {
                assert!(is_yaml11_float(n), "{n} in {line:?}");
                checked += 1;
            }
        }
    }
    assert!(
        checked >= 3 * PATHS.iter().filter(|p| !p.is_scalar()).count(),
        "only {checked} numbers checked:\n{text}"
    );
}

/// PyYAML (YAML 1.1, as ROS reads parameter files) and Python's tomllib
/// are independent parsers; each must read every gain as the same float.
#[test]
fn python_yaml_and_toml_readers_agree_when_present() {
    let probe = "import struct, sys, tomllib, yaml\n\
        def bits(v):\n    assert type(v) is float, repr(v)\n    return '%016x' % struct.unpack('<Q', struct.pack('<d', v))[0]\n\
        docs = [yaml.safe_load(open('g.yaml', encoding='utf-8')), tomllib.load(open('g.toml', 'rb'))]\n\
        for doc in docs:\n\
        \x20   print(doc['provenance']['objective'].encode('utf-8').hex())\n\
        \x20   for section in ['fpid', 'attitude', 'filter']:\n\
        \x20       for name, v in doc[section].items():\n\
        \x20           vs = v if isinstance(v, list) else [v]\n\
        \x20           for k, x in enumerate(vs):\n\
        \x20               print('%s.%s%s %s' % (section, name, '[%d]' % k if isinstance(v, list) else '', bits(x)))\n";
    let ready = Command::new("python3")
        .args(["-c", "import tomllib, yaml"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ready {
        eprintln!(
            "SKIPPED python_yaml_and_toml_readers_agree_when_present: python3 with PyYAML and tomllib is not installed"
        );
        return;
    }
    let (g, p) = (tricky_gains(), hostile_provenance());
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("g.yaml"), export(&g, &p, Format::Yaml)).unwrap();
    std::fs::write(dir.path().join("g.toml"), export(&g, &p, Format::Toml)).unwrap();
    std::fs::write(dir.path().join("probe.py"), probe).unwrap();
    let out = run(Command::new("python3")
        .current_dir(dir.path())
        .arg("probe.py"));
    let mut want = vec![hex(p.objective.as_bytes())];
    want.extend(
        expected_bits(&g)
            .into_iter()
            .map(|(k, b)| format!("{k} {b:016x}")),
    );
    let want = [want.clone(), want].concat();
    assert_eq!(out.lines().collect::<Vec<_>>(), want);
}

#[test]
fn parse_refuses_write_only_formats_and_reports_bad_gains() {
    for f in [Format::Yaml, Format::C, Format::Csv] {
        assert_eq!(parse("", f), Err(ParseError::Unsupported(f)));
    }
    let e = parse("[fpid]\nkp = [1.0, -2.0, 3.0]\n", Format::Toml).unwrap_err();
    assert!(
        matches!(&e, ParseError::Gains(g) if g.field == "fpid.kp[1]"),
        "{e}"
    );
    assert!(matches!(
        parse("[fpid", Format::Toml),
        Err(ParseError::Syntax { .. })
    ));
    // JSON that holds a refused value is a gain's error, not a syntax one.
    let e = parse(r#"{"fpid": {"kp": [1, 1e400, 1]}}"#, Format::Json).unwrap_err();
    assert!(
        matches!(&e, ParseError::Gains(g) if g.field == "fpid.kp[1]"),
        "{e}"
    );
    let e = parse(
        r#"{"fpid": {"kp": [1, 1, 1], "kp": [2, 2, 2]}}"#,
        Format::Json,
    )
    .unwrap_err();
    assert!(
        matches!(&e, ParseError::Gains(g) if g.field == "fpid.kp"),
        "{e}"
    );
    let e = parse(r#"{"provenance": {"objective": 1}}"#, Format::Json).unwrap_err();
    assert!(
        matches!(&e, ParseError::Provenance { field, .. } if field == "objective"),
        "{e}"
    );
    assert!(
        e.to_string()
            .starts_with("provenance.objective: invalid type"),
        "{e}"
    );
    let e = parse(r#"{"provenance": {"objective": "o", "controller": "c", "quadtune_version": "0", "evaluations": 30.0}}"#, Format::Json).unwrap_err();
    assert!(e.to_string().starts_with("provenance.evaluations: "), "{e}");
    let e = parse(r#"{"provenance": {"controller": "c"}}"#, Format::Json).unwrap_err();
    assert!(
        e.to_string().starts_with("provenance: missing field"),
        "{e}"
    );
    // A partial file without provenance is still a gains file.
    let file = parse("[attitude]\neps = [0.1, 0.2, 0.3]\n", Format::Toml).unwrap();
    assert_eq!(file.provenance, None);
    assert_eq!(file.gains.attitude.eps, [0.1, 0.2, 0.3]);
}

// ----- C ----------------------------------------------------------------------

/// A C file that uses every array through the index constants and prints
/// each value's bits and each provenance macro's bytes.
fn c_probe(g: &Gains) -> String {
    let mut src = String::from(
        "#include <stdio.h>\n#include <string.h>\n#include \"gains.h\"\n#include \"gains.h\"\n\
         static void bits(const char *name, double v) {\n\
           unsigned long long u;\n  memcpy(&u, &v, sizeof u);\n  printf(\"%s %016llx\\n\", name, u);\n}\n\
         static void bytes(const char *name, const char *s, size_t n) {\n\
           size_t i;\n  printf(\"%s \", name);\n\
           for (i = 0; i < n; i++) printf(\"%02x\", (unsigned char)s[i]);\n  printf(\"\\n\");\n}\n\
         #define STR(name, m) bytes(name, m, sizeof(m) - 1)\n\
         int main(void) {\n",
    );
    for e in entries(g) {
        let name = format!("QT_{}", e.upper());
        if e.is_scalar() {
            src += &format!("  bits(\"{}\", {name});\n", slot_name(&e, 0));
        } else {
            let prefix = if e.axes == ["N", "Z", "P"] {
                "FOU"
            } else {
                "AXIS"
            };
            for (k, a) in e.axes.iter().enumerate() {
                let idx = format!("QT_{prefix}_{}", a.to_uppercase());
                src += &format!("  bits(\"{}\", {name}[{idx}]);\n", slot_name(&e, k));
            }
            src += &format!("  if (sizeof {name} / sizeof {name}[0] != QT_AXIS_COUNT) return 1;\n");
        }
    }
    for key in [
        "OBJECTIVE",
        "CONTROLLER",
        "OPTIMIZER",
        "QUADTUNE_VERSION",
        "CREATED",
    ] {
        src += &format!(
            "#ifdef QT_PROVENANCE_{key}\n  STR(\"{key}\", QT_PROVENANCE_{key});\n#endif\n"
        );
    }
    for key in ["SEED", "EVALUATIONS"] {
        src += &format!(
            "#ifdef QT_PROVENANCE_{key}\n  printf(\"{key} %llu\\n\", QT_PROVENANCE_{key});\n#endif\n"
        );
    }
    for key in ["COST", "BASELINE_COST"] {
        src += &format!(
            "#ifdef QT_PROVENANCE_{key}\n  bits(\"{key}\", QT_PROVENANCE_{key});\n#endif\n"
        );
    }
    src += "  return 0;\n}\n";
    src
}

/// What the probe (C or Rust) must print for `g` and `p`.
fn probe_expectation(g: &Gains, p: &Provenance) -> BTreeMap<String, String> {
    let mut want: BTreeMap<String, String> = expected_bits(g)
        .into_iter()
        .map(|(k, b)| (k, format!("{b:016x}")))
        .collect();
    let strings = [
        ("OBJECTIVE", Some(&p.objective)),
        ("CONTROLLER", Some(&p.controller)),
        ("OPTIMIZER", p.optimizer.as_ref()),
        ("QUADTUNE_VERSION", Some(&p.quadtune_version)),
        ("CREATED", p.created.as_ref()),
    ];
    for (k, v) in strings {
        if let Some(v) = v {
            want.insert(k.into(), hex(v.as_bytes()));
        }
    }
    for (k, v) in [
        ("SEED", p.seed),
        ("EVALUATIONS", p.evaluations.map(|n| n as u64)),
    ] {
        if let Some(v) = v {
            want.insert(k.into(), v.to_string());
        }
    }
    for (k, v) in [("COST", p.cost), ("BASELINE_COST", p.baseline_cost)] {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            want.insert(k.into(), format!("{:016x}", v.to_bits()));
        }
    }
    want
}

fn parse_probe_output(out: &str) -> BTreeMap<String, String> {
    out.lines()
        .map(|l| {
            let (k, v) = l.split_once(' ').unwrap_or((l, ""));
            (k.to_string(), v.to_string())
        })
        .collect()
}

#[test]
fn c_header_compiles_warning_free_and_holds_the_exact_gains() {
    if !tool_exists("gcc") {
        eprintln!(
            "SKIPPED c_header_compiles_warning_free_and_holds_the_exact_gains: gcc is not installed"
        );
        return;
    }
    let g = tricky_gains();
    for p in [plain_provenance(), hostile_provenance(), all_none()] {
        let dir = tempfile::tempdir().unwrap();
        let header = export(&g, &p, Format::C);
        std::fs::write(dir.path().join("gains.h"), &header).unwrap();
        std::fs::write(dir.path().join("probe.c"), c_probe(&g)).unwrap();
        // A file that includes the header and uses nothing: firmware
        // includes it from many files, which must stay warning-free.
        std::fs::write(
            dir.path().join("unused.c"),
            "#include \"gains.h\"\nint qt_unused(void);\nint qt_unused(void) { return 0; }\n",
        )
        .unwrap();
        let gcc = |args: &[&str]| {
            run(Command::new("gcc")
                .current_dir(dir.path())
                .args(["-Wall", "-Wextra", "-Werror"])
                .args(args))
        };
        gcc(&["-c", "unused.c", "-o", "unused.o"]);
        for std in ["-std=c89", "-std=c99"] {
            gcc(&[std, "-pedantic", "-c", "unused.c", "-o", "unused-std.o"]);
            // The header alone, compiled as a C file (a common header check):
            // none of its constants is used there.
            gcc(&[
                std,
                "-pedantic",
                "-x",
                "c",
                "-c",
                "gains.h",
                "-o",
                "gains.o",
            ]);
        }
        gcc(&[
            "-std=c99",
            "-pedantic",
            "-Wcomment",
            "-Wshadow",
            "probe.c",
            "-o",
            "probe",
        ]);
        let out = run(&mut Command::new(dir.path().join("probe")));
        assert_eq!(
            parse_probe_output(&out),
            probe_expectation(&g, &p),
            "header:\n{header}"
        );
        if tool_exists("g++") {
            run(Command::new("g++").current_dir(dir.path()).args([
                "-x",
                "c++",
                "-std=c++11",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-fsyntax-only",
                "unused.c",
            ]));
        }
    }
}

/// A build that would round the header's constants to float does not
/// compile; two different gain sets in one translation unit do not either,
/// where one header twice does (the probe includes it twice).
#[test]
fn c_header_refuses_float_constants_and_a_second_gain_set() {
    if !tool_exists("gcc") {
        eprintln!("SKIPPED c_header_refuses_float_constants_and_a_second_gain_set: no gcc");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str| std::fs::write(dir.path().join(name), text).unwrap();
    let mut other = Gains::paper();
    other.fpid.kp[0] = 6.0;
    write(
        "a.h",
        &export(&Gains::paper(), &plain_provenance(), Format::C),
    );
    write("b.h", &export(&other, &plain_provenance(), Format::C));
    write(
        "one.c",
        "#include \"a.h\"\n#include \"a.h\"\ndouble kp(void);\ndouble kp(void) { return QT_FPID_KP[0]; }\n",
    );
    write("two.c", "#include \"a.h\"\n#include \"b.h\"\nint two;\n");
    let gcc = |args: &[&str]| {
        Command::new("gcc")
            .current_dir(dir.path())
            .args([
                "-std=c99",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-c",
                "-o",
                "/dev/null",
            ])
            .args(args)
            .output()
            .unwrap()
    };
    assert!(gcc(&["one.c"]).status.success());
    let single = gcc(&["-fsingle-precision-constant", "one.c"]);
    assert!(!single.status.success(), "float constants compiled");
    let why = String::from_utf8_lossy(&single.stderr);
    assert!(why.contains("qt_gains_need_double_constants_"), "{why}");
    let allowed = gcc(&[
        "-fsingle-precision-constant",
        "-DQT_ALLOW_FLOAT_GAINS",
        "one.c",
    ]);
    assert!(
        allowed.status.success(),
        "{}",
        String::from_utf8_lossy(&allowed.stderr)
    );
    // As C++, with old-style casts an error: the check is C++'s own cast.
    if tool_exists("g++") {
        let gxx = Command::new("g++")
            .current_dir(dir.path())
            .args([
                "-x",
                "c++",
                "-std=c++98",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-Wold-style-cast",
            ])
            .args(["-pedantic", "-c", "-o", "/dev/null", "one.c"])
            .output()
            .unwrap();
        assert!(
            gxx.status.success(),
            "{}",
            String::from_utf8_lossy(&gxx.stderr)
        );
    }
    let two = gcc(&["two.c"]);
    assert!(!two.status.success(), "a second gain set was included");
    assert!(
        String::from_utf8_lossy(&two.stderr).contains("QT_FPID_KP"),
        "{}",
        String::from_utf8_lossy(&two.stderr)
    );
}

#[test]
fn c_header_shape() {
    let h = export(&Gains::paper(), &plain_provenance(), Format::C);
    assert!(h.starts_with("/*\n"));
    // The guard is a function of the header's gains and provenance.
    let guard = h
        .lines()
        .find_map(|l| l.strip_prefix("#ifndef "))
        .expect("an include guard");
    let hex = guard
        .strip_prefix("QUADTUNE_GAINS_")
        .and_then(|g| g.strip_suffix("_H"))
        .expect("QUADTUNE_GAINS_<hash>_H");
    assert!(
        hex.len() == 16 && hex.chars().all(|c| c.is_ascii_hexdigit()),
        "{guard}"
    );
    assert!(h.contains(&format!("#ifndef {guard}\n#define {guard}\n")));
    assert!(h.trim_end().ends_with(&format!("#endif /* {guard} */")));
    assert_eq!(h, export(&Gains::paper(), &plain_provenance(), Format::C));
    let mut other = Gains::paper();
    other.attitude.eps[2] = 0.021;
    let h2 = export(&other, &plain_provenance(), Format::C);
    assert!(!h2.contains(guard), "another gain set, another guard");
    assert!(
        h.contains(
            "static const double QT_FPID_KP[3] QT_UNUSED_ = { 5.0 /* x */, 5.0 /* y */, 10.0 /* z */ };"
        ),
        "{h}"
    );
    assert!(h.contains("static const double QT_FILTER_OMEGA_F QT_UNUSED_ = 20.0;"));
    assert!(h.contains("#if defined(__GNUC__)\n#define QT_UNUSED_ __attribute__((unused))\n"));
    assert!(
        h.contains("#undef QT_UNUSED_\n"),
        "the helper macro does not leak"
    );
    assert!(h.contains("enum { QT_AXIS_X = 0, QT_AXIS_Y = 1, QT_AXIS_Z = 2 };"));
    assert!(h.contains("enum { QT_AXIS_PHI = 0, QT_AXIS_THETA = 1, QT_AXIS_PSI = 2 };"));
    assert!(h.contains("enum { QT_FOU_N = 0, QT_FOU_Z = 1, QT_FOU_P = 2 };"));
    assert!(h.contains(" * seed:             987654321\n"), "{h}");
    assert!(h.contains("#define QT_PROVENANCE_SEED 987654321ULL\n"));
    let includes: Vec<&str> = h.lines().filter(|l| l.starts_with("#include")).collect();
    assert!(includes.is_empty(), "{includes:?}");
    assert!(!h.contains("inf") && !h.contains("nan") && !h.contains("NaN"));
}

// ----- Rust -------------------------------------------------------------------

fn rust_probe(g: &Gains) -> String {
    let mut src = String::from(
        "mod gains {\n    include!(\"gains.rs\");\n}\nuse gains::*;\n\
         fn bits(name: &str, v: f64) { println!(\"{name} {:016x}\", v.to_bits()); }\n\
         fn bytes(name: &str, s: &str) { let h: String = s.bytes().map(|b| format!(\"{b:02x}\")).collect(); println!(\"{name} {h}\"); }\n\
         fn main() {\n",
    );
    for e in entries(g) {
        if e.is_scalar() {
            src += &format!("    bits(\"{}\", {});\n", slot_name(&e, 0), e.upper());
        } else {
            let prefix = if e.axes == ["N", "Z", "P"] {
                "FOU"
            } else {
                "AXIS"
            };
            for (k, a) in e.axes.iter().enumerate() {
                src += &format!(
                    "    bits(\"{}\", {}[{prefix}_{}]);\n",
                    slot_name(&e, k),
                    e.upper(),
                    a.to_uppercase()
                );
            }
        }
    }
    src += "    bytes(\"OBJECTIVE\", PROVENANCE_OBJECTIVE);\n    bytes(\"CONTROLLER\", PROVENANCE_CONTROLLER);\n\
            bytes(\"QUADTUNE_VERSION\", PROVENANCE_QUADTUNE_VERSION);\n\
            if let Some(s) = PROVENANCE_OPTIMIZER { bytes(\"OPTIMIZER\", s); }\n\
            if let Some(s) = PROVENANCE_CREATED { bytes(\"CREATED\", s); }\n\
            if let Some(n) = PROVENANCE_SEED { println!(\"SEED {n}\"); }\n\
            if let Some(n) = PROVENANCE_EVALUATIONS { println!(\"EVALUATIONS {n}\"); }\n\
            if let Some(v) = PROVENANCE_COST { if v.is_finite() { bits(\"COST\", v); } }\n\
            if let Some(v) = PROVENANCE_BASELINE_COST { if v.is_finite() { bits(\"BASELINE_COST\", v); } else { println!(\"NONFINITE_BASELINE {v}\"); } }\n\
            }\n";
    src
}

#[test]
fn rust_module_compiles_warning_free_and_holds_the_exact_gains() {
    if !tool_exists("rustc") {
        eprintln!(
            "SKIPPED rust_module_compiles_warning_free_and_holds_the_exact_gains: rustc is not on PATH"
        );
        return;
    }
    let g = tricky_gains();
    for p in [plain_provenance(), hostile_provenance()] {
        let dir = tempfile::tempdir().unwrap();
        let module = export(&g, &p, Format::Rust);
        std::fs::write(dir.path().join("gains.rs"), &module).unwrap();
        std::fs::write(dir.path().join("probe.rs"), rust_probe(&g)).unwrap();
        std::fs::write(
            dir.path().join("wrapper.rs"),
            "//! A crate that uses the module as a module file.\n/// The gains.\npub mod gains;\n",
        )
        .unwrap();
        let rustc = || {
            let mut c = Command::new("rustc");
            c.current_dir(dir.path())
                .args(["--edition", "2021", "-D", "warnings"]);
            c
        };
        // On its own, as the brief's `rustc --crate-type lib` does.
        run(rustc().args([
            "--crate-type",
            "lib",
            "--emit=metadata",
            "--crate-name",
            "gains",
            "gains.rs",
        ]));
        // As a module file of a crate that denies missing docs.
        run(rustc().args([
            "-D",
            "missing_docs",
            "--crate-type",
            "lib",
            "--emit=metadata",
            "wrapper.rs",
        ]));
        // As a module file of a binary that uses one constant of many.
        std::fs::write(
            dir.path().join("main.rs"),
            "#![deny(warnings)]\nmod gains;\nfn main() { let _ = gains::FPID_KP; }\n",
        )
        .unwrap();
        run(rustc().args(["--crate-type", "bin", "--emit=metadata", "main.rs"]));
        // Through include!, run to read the values back.
        run(rustc().args(["-C", "opt-level=0", "probe.rs", "-o", "probe"]));
        let out = run(&mut Command::new(dir.path().join("probe")));
        let mut got = parse_probe_output(&out);
        if let Some(b) = p.baseline_cost.filter(|b| !b.is_finite()) {
            assert_eq!(got.remove("NONFINITE_BASELINE"), Some(b.to_string()));
        }
        assert_eq!(got, probe_expectation(&g, &p), "module:\n{module}");
    }
}

#[test]
fn rust_module_shape() {
    let m = export(&Gains::paper(), &plain_provenance(), Format::Rust);
    assert!(
        m.contains("pub const FPID_KP: [f64; 3] = [5.0, 5.0, 10.0];"),
        "{m}"
    );
    assert!(m.contains("pub const FILTER_OMEGA_F: f64 = 20.0;"));
    assert!(m.contains("pub const PROVENANCE_SEED: Option<u64> = Some(987654321);"));
    assert!(m.contains("pub const AXIS_PSI: usize = 2;"));
    assert!(
        !m.contains("//!") && !m.contains("#!["),
        "no inner attributes, so include! works"
    );
    let lines: Vec<&str> = m.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        if line.starts_with("pub const ") {
            assert_eq!(lines[i - 1], "#[allow(dead_code)]", "{line}");
        }
    }
}

// ----- MATLAB -----------------------------------------------------------------

/// Checks the script line by line: comment, blank, `name = struct();`,
/// `name = [a, b, c];`, `name = a;` or `a.b.c = name;` (a defined name),
/// each optionally followed by a `%` comment. Returns the numeric
/// assignments.
fn matlab_structure(script: &str) -> BTreeMap<String, Vec<f64>> {
    let is_ident = |s: &str| {
        s.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
            && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && s.len() <= 63
    };
    let mut vars: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut structs: Vec<String> = Vec::new();
    for (n, line) in script.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('%') {
            assert!(
                line != "%{" && line != "%}",
                "line {n}: block comment marker"
            );
            continue;
        }
        let code = line.split_once('%').map_or(line, |(c, _)| c).trim();
        let stmt = code
            .strip_suffix(';')
            .unwrap_or_else(|| panic!("line {n} lacks `;`: {line}"));
        let (lhs, rhs) = stmt
            .split_once(" = ")
            .unwrap_or_else(|| panic!("line {n} is not an assignment: {line}"));
        let path: Vec<&str> = lhs.split('.').collect();
        assert!(path.iter().all(|p| is_ident(p)), "line {n}: bad name {lhs}");
        if rhs == "struct()" {
            assert_eq!(path.len(), 1, "line {n}");
            structs.push(lhs.to_string());
        } else if path.len() > 1 {
            assert!(
                structs.contains(&path[0].to_string()),
                "line {n}: {} is not a struct",
                path[0]
            );
            assert!(vars.contains_key(rhs), "line {n}: {rhs} is not defined");
        } else {
            let numbers = rhs
                .strip_prefix('[')
                .and_then(|r| r.strip_suffix(']'))
                .unwrap_or(rhs);
            let values: Vec<f64> = numbers
                .split(", ")
                .map(|s| {
                    s.parse()
                        .unwrap_or_else(|_| panic!("line {n}: `{s}` is not a number"))
                })
                .collect();
            assert!(
                rhs.starts_with('[') == (values.len() > 1),
                "line {n}: {rhs}"
            );
            assert!(
                vars.insert(lhs.to_string(), values).is_none(),
                "line {n}: {lhs} twice"
            );
        }
    }
    vars
}

#[test]
fn matlab_script_is_well_formed_and_exact() {
    let g = tricky_gains();
    for p in [plain_provenance(), hostile_provenance()] {
        let script = export(&g, &p, Format::Matlab);
        let vars = matlab_structure(&script);
        let mut got = Vec::new();
        for e in entries(&g) {
            let name = format!("qt_{}_{}", e.path.section, e.path.name);
            let values = vars.get(&name).unwrap_or_else(|| panic!("{name} missing"));
            got.extend(
                values
                    .iter()
                    .enumerate()
                    .map(|(k, v)| (slot_name(&e, k), v.to_bits())),
            );
            assert!(script.contains(&format!(
                "quadtune_gains.{}.{} = {name};",
                e.path.section, e.path.name
            )));
        }
        assert_eq!(got, expected_bits(&g));
    }
}

#[test]
fn matlab_script_runs_in_octave() {
    let octave = ["octave-cli", "octave"]
        .into_iter()
        .find(|t| tool_exists(t));
    let Some(octave) = octave else {
        eprintln!(
            "SKIPPED matlab_script_runs_in_octave: octave is not installed (the structural test still ran)"
        );
        return;
    };
    let g = tricky_gains();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("qt_gains.m"),
        export(&g, &hostile_provenance(), Format::Matlab),
    )
    .unwrap();
    let mut probe = String::from("qt_gains;\n");
    for e in entries(&g) {
        let (s, n) = (e.path.section, e.path.name);
        probe += &format!(
            "v = qt_{s}_{n}; assert(isequal(size(v), [1, {len}])); assert(isequal(quadtune_gains.{s}.{n}, v));\n\
             for k = 1:numel(v), printf('{s}.{n}%s %s\\n', idx({len}, k), num2hex(v(k))); end\n",
            len = e.values.len()
        );
    }
    let probe = format!(
        "1;\nfunction s = idx(len, k)\n  if len == 1, s = ''; else s = sprintf('[%d]', k - 1); end\nend\n{probe}"
    );
    std::fs::write(dir.path().join("probe.m"), probe).unwrap();
    let out = run(Command::new(octave).current_dir(dir.path()).args([
        "--no-gui",
        "--norc",
        "--quiet",
        "--no-window-system",
        "probe.m",
    ]));
    let got: Vec<(String, u64)> = out
        .lines()
        .map(|l| {
            let (k, v) = l.split_once(' ').unwrap();
            (k.to_string(), u64::from_str_radix(v, 16).unwrap())
        })
        .collect();
    assert_eq!(got, expected_bits(&g), "octave printed:\n{out}");
}

// ----- CSV, Markdown ----------------------------------------------------------

#[test]
fn csv_has_provenance_comments_then_exact_rows() {
    let g = tricky_gains();
    let text = export(&g, &hostile_provenance(), Format::Csv);
    let mut lines = text.lines();
    let comments: Vec<&str> = lines.by_ref().take_while(|l| l.starts_with("# ")).collect();
    assert!(comments.iter().any(
        |c| c.starts_with("# objective: hover *\\/") || c.starts_with("# objective: hover */")
    ));
    assert!(
        comments.contains(&"# seed: 18446744073709551615"),
        "{comments:?}"
    );
    // take_while consumed the header line.
    assert!(text.contains("\nsection,name,axis,value\n"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.iter().all(|r| r.len() == 4), "{rows:?}");
    let got: Vec<(String, u64)> = rows
        .iter()
        .map(|r| {
            let e = entries(&g)
                .into_iter()
                .find(|e| e.path.section == r[0] && e.path.name == r[1])
                .unwrap();
            let k = e.axes.iter().position(|a| *a == r[2]);
            assert_eq!(k.is_none(), r[2].is_empty(), "axis {} of {}", r[2], r[1]);
            (
                slot_name(&e, k.unwrap_or(0)),
                r[3].parse::<f64>().unwrap().to_bits(),
            )
        })
        .collect();
    assert_eq!(got, expected_bits(&g));
    assert_eq!(
        comments.len(),
        1 + hostile_provenance().lines().len(),
        "a string broke a comment line"
    );
}

#[test]
fn markdown_export_lists_provenance_and_every_value() {
    let text = export(&Gains::paper(), &plain_provenance(), Format::Markdown);
    assert!(
        text.contains("- objective: hover-step\n- controller: iasmc\n"),
        "{text}"
    );
    assert!(
        text.contains("- cost change from baseline: -97.53 %"),
        "{text}"
    );
    assert!(text.contains("| Gain | Axis | Value |"));
    assert!(!text.contains("Baseline |"));
    assert!(text.contains("| kP (`fpid.kp`) | z | 10 |"), "{text}");
    assert!(text.contains("| ε (`attitude.eps`) | ψ | 0.02 |"), "{text}");
    assert!(
        text.contains("| ω_f (`filter.omega_f`) | — | 20 |"),
        "{text}"
    );
    let rows = text
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| Gain"))
        .count();
    let values: usize = PATHS.iter().map(|p| p.axes.len().max(1)).sum();
    assert_eq!(rows, values);
    // Hostile strings cannot add list items, rows or headings.
    let hostile = export(&Gains::paper(), &hostile_provenance(), Format::Markdown);
    assert_eq!(
        hostile.lines().count(),
        text.lines().count() - 1,
        "{hostile}"
    ); // no cost-change line
}

#[test]
fn comparison_table_sets_tuned_beside_its_start_with_the_change() {
    let mut tuned = Gains::paper();
    tuned.fpid.kp[0] = 6.0;
    tuned.attitude.phi_up[1] = 0.4;
    tuned.attitude.alpha[2] = 1.0 + 1e-9;
    // A start other than the paper's gains is not labelled the paper's.
    let mut start = Gains::paper();
    start.attitude.k2[0] = 0.0;
    let t = comparison_table(&tuned, &start);
    assert!(
        t.contains("### Table 4: IT2 fuzzy PID position loop (per axis x, y, z)"),
        "{t}"
    );
    assert!(t.contains("### Table 6: IASMC attitude loop (per axis φ, θ, ψ)"));
    assert!(
        t.contains("| Gain | Axis | Start | Tuned | Change |"),
        "{t}"
    );
    assert!(t.contains("Change is relative to the Start column."), "{t}");
    assert!(!t.contains("aseline") && !t.contains("paper"), "{t}");
    let from_paper = comparison_table(&tuned, &Gains::paper());
    assert!(
        from_paper.contains("| Gain | Axis | Start (paper) | Tuned | Change |"),
        "{from_paper}"
    );
    assert!(
        t.contains("| kP (`fpid.kp`) | x | 5 | 6 | +20.00 % |"),
        "{t}"
    );
    assert!(t.contains("| kP (`fpid.kp`) | y | 5 | 5 | 0 % |"));
    assert!(
        t.contains("| φ_up (`attitude.phi_up`) | θ | 0.8 | 0.4 | -50.00 % |"),
        "{t}"
    );
    assert!(
        t.contains("| α (`attitude.alpha`) | ψ | 1 | 1 | +1.00e-7 % |"),
        "{t}"
    );
    assert!(
        t.contains("| k2 (`attitude.k2`) | φ | 0 | 0.01 | n/a (from 0) |"),
        "{t}"
    );
    // Table 4 holds exactly the four fuzzy PID gains, Table 6 the four IASMC ones.
    let table4: String = t.split("### ").nth(1).unwrap().to_string();
    assert_eq!(table4.matches("(`fpid.").count(), 12, "{table4}");
    let table6: String = t.split("### ").nth(2).unwrap().to_string();
    for name in ["eps", "phi_up", "phi_down", "alpha"] {
        assert_eq!(
            table6.matches(&format!("(`attitude.{name}`)")).count(),
            3,
            "{table6}"
        );
    }
    assert!(
        markdown_report(&tuned, &plain_provenance(), Some(&start))
            .contains("| kP (`fpid.kp`) | x | 5 | 6 | +20.00 % |")
    );
}

#[test]
fn every_schema_path_appears_in_the_report_and_the_csv() {
    let g = Gains::paper();
    let md = comparison_table(&g, &g);
    let csv = export(&g, &all_none(), Format::Csv);
    for p in PATHS.iter() {
        assert!(
            md.contains(&format!("(`{}`)", p.dotted())),
            "{}",
            p.dotted()
        );
        assert!(
            csv.contains(&format!("\n{},{},", p.section, p.name)),
            "{}",
            p.dotted()
        );
    }
}

#[test]
fn hostile_strings_stay_inside_their_comments() {
    // Line counts do not depend on the provenance text: no string starts a
    // new line in any format.
    let g = Gains::paper();
    for f in Format::ALL {
        let plain = export(&g, &plain_provenance(), f).lines().count();
        let hostile = export(&g, &hostile_provenance(), f).lines().count();
        // Markdown drops its cost-change line (non-finite baseline cost);
        // C drops the BASELINE_COST macro.
        let allowance = usize::from(matches!(f, Format::Markdown | Format::C));
        assert_eq!(hostile + allowance, plain, "{f}");
    }
}
