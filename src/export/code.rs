//! Source code for the builds that fly or simulate the gains: a C header, a
//! Rust module and a MATLAB/Octave script.
//!
//! Each starts with a comment block holding the provenance and also exposes
//! it as constants (C macros, Rust consts) so firmware can log which gain set
//! it runs. Gains are written with `number::exact`, which C, Rust and MATLAB
//! parse to the same bits; the tests compile and run the C and Rust outputs
//! to check that.

use std::fmt::Write;

use super::meta::{Entry, axis_sets, entries};
use super::{Provenance, banner, escape, number};
use crate::control::gains::Gains;

/// Per axis set: which identifiers (as `name(entry)`) are indexed by it.
fn axis_users(entries: &[Entry], axes: &[&str], name: impl Fn(&Entry) -> String) -> String {
    entries
        .iter()
        .filter(|e| e.axes == axes)
        .map(name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Wrap `text` at spaces into lines of at most 76 characters (unless one
/// word is longer), each starting with `prefix`.
fn wrap(prefix: &str, text: &str) -> String {
    let mut out = String::new();
    let mut line = prefix.to_string();
    for word in text.split(' ') {
        if line.len() + word.len() + 1 > 76 && line.len() > prefix.len() {
            out.push_str(line.trim_end());
            out.push('\n');
            line = prefix.to_string();
        }
        line.push_str(word);
        line.push(' ');
    }
    out.push_str(line.trim_end());
    out.push('\n');
    out
}

/// The C header: see [`super::Format::C`].
///
/// C89, C99 or C++, and includes nothing, so it drops into any firmware
/// build (its `QT_PROVENANCE_SEED` and `QT_PROVENANCE_EVALUATIONS` are
/// `unsigned long long`, C99's and C++11's, and only those two need it).
///
/// The include guard is named after a hash of the rest of the header
/// ([`guard`]): the same file twice is included once, and two different
/// gain sets in one translation unit collide loudly (redefined constants)
/// instead of the second being skipped. A declaration whose array size is
/// negative unless `16777217.0` is a double stops a build that rounds
/// unsuffixed constants to `float` (GCC's `-fsingle-precision-constant`, or
/// a 32-bit `double` as on AVR), which would change every gain without a
/// word; `QT_ALLOW_FLOAT_GAINS` accepts the rounding.
///
/// GCC does not report unused `static const` variables defined in an
/// included header, but it does when the header is the file compiled
/// (`gcc -x c -Wall -Wextra -Werror -c gains.h`, a common header check):
/// so each constant is marked `__attribute__((unused))` where the compiler
/// is GCC-compatible (`__GNUC__`: GCC, Clang), and plain elsewhere.
pub(crate) fn c(gains: &Gains, p: &Provenance) -> String {
    let entries = entries(gains);
    let mut out = format!("/*\n * {}\n *\n", banner());
    for (key, v) in p.lines() {
        writeln!(
            out,
            " * {:<17} {}",
            format!("{key}:"),
            escape::c_comment(&v)
        )
        .unwrap();
    }
    out.push_str(
        " *\n * QT_PROVENANCE_* macros repeat the known fields for firmware logs; an\n \
         * unknown field (or a non-finite cost) has no macro, test with #ifdef.\n */\n",
    );
    let head = out.len();
    out.push_str(
        "/*\n * Every gain below is an exact double constant. Where constants are\n \
         * rounded to float (GCC's -fsingle-precision-constant, or a target whose\n \
         * double is 32 bits, such as AVR), this declaration's array size is -1\n \
         * and the build stops; define QT_ALLOW_FLOAT_GAINS to accept the rounding.\n */\n\
         #ifndef QT_ALLOW_FLOAT_GAINS\n\
         #ifdef __cplusplus\n\
         extern char qt_gains_need_double_constants_[static_cast<long>(16777217.0) == 16777217L ? 1 : -1];\n\
         #else\n\
         extern char qt_gains_need_double_constants_[(long)16777217.0 == 16777217L ? 1 : -1];\n\
         #endif\n\
         #endif\n\n",
    );
    out.push_str(
        "/* A program uses only some of the constants: the rest must not warn. */\n\
         #if defined(__GNUC__)\n#define QT_UNUSED_ __attribute__((unused))\n\
         #else\n#define QT_UNUSED_\n#endif\n\n",
    );

    let strings = [
        ("OBJECTIVE", Some(&p.objective)),
        ("CONTROLLER", Some(&p.controller)),
        ("OPTIMIZER", p.optimizer.as_ref()),
        ("QUADTUNE_VERSION", Some(&p.quadtune_version)),
        ("CREATED", p.created.as_ref()),
        ("VALIDATION", p.validation.as_ref()),
        ("PICK", p.pick.as_ref()),
    ];
    for (key, v) in strings {
        if let Some(v) = v {
            writeln!(out, "#define QT_PROVENANCE_{key} {}", escape::c_string(v)).unwrap();
        }
    }
    let ints = [
        ("SEED", p.seed),
        ("EVALUATIONS", p.evaluations.map(|n| n as u64)),
    ];
    for (key, v) in ints {
        if let Some(v) = v {
            writeln!(out, "#define QT_PROVENANCE_{key} {v}ULL").unwrap();
        }
    }
    for (key, v) in [("COST", p.cost), ("BASELINE_COST", p.baseline_cost)] {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            let lit = number::exact(v);
            let lit = if v.is_sign_negative() {
                format!("({lit})")
            } else {
                lit
            };
            writeln!(out, "#define QT_PROVENANCE_{key} {lit}").unwrap();
        }
    }

    let c_name = |e: &Entry| format!("QT_{}", e.upper());
    out.push_str("\n/* Length of every per-axis array. */\n#define QT_AXIS_COUNT 3\n");
    for (prefix, axes) in axis_sets(&entries) {
        out.push_str("\n/*\n");
        let users = axis_users(&entries, axes, c_name);
        out.push_str(&wrap(" * ", &format!("Axis indices of {users}.")));
        out.push_str(" */\n");
        let items: Vec<String> = axes
            .iter()
            .enumerate()
            .map(|(i, a)| format!("QT_{prefix}_{} = {i}", a.to_uppercase()))
            .collect();
        writeln!(out, "enum {{ {} }};", items.join(", ")).unwrap();
    }

    for e in &entries {
        let m = &e.path;
        writeln!(out, "\n/* {}: {} */", e.path.dotted(), m.description).unwrap();
        if e.is_scalar() {
            writeln!(
                out,
                "static const double {} QT_UNUSED_ = {};",
                c_name(e),
                number::exact(e.values[0])
            )
            .unwrap();
        } else {
            let items: Vec<String> = e
                .values
                .iter()
                .zip(e.axes)
                .map(|(v, a)| format!("{} /* {a} */", number::exact(*v)))
                .collect();
            writeln!(
                out,
                "static const double {}[{}] QT_UNUSED_ = {{ {} }};",
                c_name(e),
                e.values.len(),
                items.join(", ")
            )
            .unwrap();
        }
    }
    out.push_str("\n#undef QT_UNUSED_\n");
    let name = guard(&out[head..]);
    out.insert_str(head, &format!("#ifndef {name}\n#define {name}\n\n"));
    writeln!(out, "\n#endif /* {name} */").unwrap();
    out
}

/// The C header's include guard: `QUADTUNE_GAINS_` and the 64-bit FNV-1a
/// hash of the header's body in hex, so that it is a function of the gains
/// and provenance alone.
fn guard(body: &str) -> String {
    let hash = body.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    });
    format!("QUADTUNE_GAINS_{hash:016X}_H")
}

/// `Some(x)` or `None` in Rust syntax.
fn rust_option(v: Option<String>) -> String {
    v.map_or_else(|| "None".to_string(), |s| format!("Some({s})"))
}

fn rust_f64(v: f64) -> String {
    if v.is_finite() {
        number::exact(v)
    } else if v.is_nan() {
        "f64::NAN".to_string()
    } else if v > 0.0 {
        "f64::INFINITY".to_string()
    } else {
        "f64::NEG_INFINITY".to_string()
    }
}

/// On every constant of the Rust module (see [`rust`]).
const ALLOW: &str = "#[allow(dead_code)]";

/// The Rust module: see [`super::Format::Rust`].
///
/// It has no inner attributes or inner doc comments (`//!`), so it works
/// both as a module file (`mod gains;`) and through
/// `include!(concat!(env!("OUT_DIR"), "/gains.rs"))` from a build script:
/// `include!` rejects inner attributes. A binary uses only some of the
/// constants, and the others would be `dead_code` warnings (errors under
/// `#![deny(warnings)]`); so every constant carries its own outer
/// `#[allow(dead_code)]`, the one form valid in both uses. It uses only
/// `core` types, so `no_std` firmware can use it; every item is documented,
/// so `#![deny(missing_docs)]` crates accept it.
pub(crate) fn rust(gains: &Gains, p: &Provenance) -> String {
    let entries = entries(gains);
    let mut out = format!("// {}\n//\n", banner());
    for (key, v) in p.lines() {
        writeln!(out, "// {key}: {}", escape::comment(&v)).unwrap();
    }
    out.push_str("//\n// The PROVENANCE_* constants hold the same facts for firmware logs.\n");

    let s = |v: &str| escape::rust_string(v);
    let consts = [
        (
            "Objective the gains were tuned against.",
            "OBJECTIVE",
            "&str",
            s(&p.objective),
        ),
        (
            "Controller the gains belong to.",
            "CONTROLLER",
            "&str",
            s(&p.controller),
        ),
        (
            "Optimiser that found the gains.",
            "OPTIMIZER",
            "Option<&str>",
            rust_option(p.optimizer.as_deref().map(s)),
        ),
        (
            "Seed of the tuning run.",
            "SEED",
            "Option<u64>",
            rust_option(p.seed.map(|n| n.to_string())),
        ),
        (
            "Objective value of these gains.",
            "COST",
            "Option<f64>",
            rust_option(p.cost.map(rust_f64)),
        ),
        (
            "Objective value of the gains the tuning started from (by default the paper's).",
            "BASELINE_COST",
            "Option<f64>",
            rust_option(p.baseline_cost.map(rust_f64)),
        ),
        (
            // u64, not usize: the constant must mean the same on 32-bit firmware.
            "Objective evaluations the optimiser spent.",
            "EVALUATIONS",
            "Option<u64>",
            rust_option(p.evaluations.map(|n| n.to_string())),
        ),
        (
            "Version of quadtune that tuned the gains.",
            "QUADTUNE_VERSION",
            "&str",
            s(&p.quadtune_version),
        ),
        (
            "When the gains were tuned.",
            "CREATED",
            "Option<&str>",
            rust_option(p.created.as_deref().map(s)),
        ),
        (
            "The run's held-out validation verdict.",
            "VALIDATION",
            "Option<&str>",
            rust_option(p.validation.as_deref().map(s)),
        ),
        (
            "The point picked from a trade-off run's front, and its objectives.",
            "PICK",
            "Option<&str>",
            rust_option(p.pick.as_deref().map(s)),
        ),
    ];
    for (doc, name, ty, value) in consts {
        writeln!(
            out,
            "\n/// {doc}\n{ALLOW}\npub const PROVENANCE_{name}: {ty} = {value};"
        )
        .unwrap();
    }

    let rust_name = |e: &Entry| format!("`{}`", e.upper());
    for (prefix, axes) in axis_sets(&entries) {
        let users = axis_users(&entries, axes, rust_name);
        for (i, a) in axes.iter().enumerate() {
            out.push('\n');
            out.push_str(&wrap("/// ", &format!("Index of axis `{a}` in {users}.")));
            writeln!(
                out,
                "{ALLOW}\npub const {prefix}_{}: usize = {i};",
                a.to_uppercase()
            )
            .unwrap();
        }
    }

    for e in &entries {
        let m = &e.path;
        let spelled: Vec<String> = e.values.iter().map(|v| number::exact(*v)).collect();
        if e.is_scalar() {
            writeln!(out, "\n/// `{}`: {}.", e.path.dotted(), m.description).unwrap();
            writeln!(
                out,
                "{ALLOW}\npub const {}: f64 = {};",
                e.upper(),
                spelled[0]
            )
            .unwrap();
        } else {
            writeln!(
                out,
                "\n/// `{}`: {}; ({}).",
                e.path.dotted(),
                m.description,
                e.axes.join(", ")
            )
            .unwrap();
            writeln!(
                out,
                "{ALLOW}\npub const {}: [f64; {}] = [{}];",
                e.upper(),
                e.values.len(),
                spelled.join(", ")
            )
            .unwrap();
        }
    }
    out
}

/// The MATLAB/Octave script: see [`super::Format::Matlab`].
///
/// Plain assignments only (no functions, no toolboxes), so it runs in
/// MATLAB, in Octave, and from a Simulink model callback. Each gain is a
/// `qt_SECTION_NAME` row vector, and `quadtune_gains` holds the same values
/// as a struct (`quadtune_gains.fpid.kp`) for models that take one bus
/// parameter. The provenance is in comments only: MATLAB has no literal
/// for a u64 seed, and comments cannot break the script.
pub(crate) fn matlab(gains: &Gains, p: &Provenance) -> String {
    let entries = entries(gains);
    let mut out = format!("% {}\n%\n", banner());
    for (key, v) in p.lines() {
        writeln!(out, "% {key}: {}", escape::comment(&v)).unwrap();
    }
    out.push_str(
        "%\n% Run this script (e.g. from the model's PreLoadFcn or InitFcn callback) to\n\
         % set these variables in the workspace. Vectors are rows, indexed:\n",
    );
    let m_name = |e: &Entry| matlab_name(e);
    for (_, axes) in axis_sets(&entries) {
        let users = axis_users(&entries, axes, m_name);
        out.push_str(&wrap("%   ", &format!("({}): {users}", axes.join(", "))));
    }
    out.push('\n');
    for e in &entries {
        let m = &e.path;
        let spelled: Vec<String> = e.values.iter().map(|v| number::exact(*v)).collect();
        if e.is_scalar() {
            writeln!(
                out,
                "{} = {};  % {}",
                matlab_name(e),
                spelled[0],
                m.description
            )
            .unwrap();
        } else {
            writeln!(
                out,
                "{} = [{}];  % ({}) {}",
                matlab_name(e),
                spelled.join(", "),
                e.axes.join(", "),
                m.description
            )
            .unwrap();
        }
    }
    out.push_str("\nquadtune_gains = struct();\n");
    for e in &entries {
        writeln!(
            out,
            "quadtune_gains.{}.{} = {};",
            e.path.section,
            e.path.name,
            matlab_name(e)
        )
        .unwrap();
    }
    out
}

fn matlab_name(e: &Entry) -> String {
    format!("qt_{}_{}", e.path.section, e.path.name)
}
