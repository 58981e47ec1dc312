//! A job's files: exports, history and plots.

use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};

use super::super::artefact;
use super::super::engine::EngineError;
use super::super::error::ApiError;
use super::super::extract::{ApiPath, ExportQueryParams, NoQueryParams, PlotQueryParams};
use super::super::views::is_identifier;
use super::{AppStateRef, blocking, job_dir, load_job, require_succeeded};
use crate::export::{Format, UnknownFormat};
use crate::store::JobStatus;
use crate::tune::pareto::Pick;

/// `export?pick=` as the contract's pattern says it (`api/openapi.yaml`,
/// checked by a test): an index of at most 18 digits fits a `usize`.
pub(crate) const PICK_PATTERN: &str =
    "^(knee|index:[0-9]{1,18}|min:(ise_pos|ise_att|tv_att|tv_thr|max_pos|iae_pos|iae_att))$";
/// `export?where=`: numbers with at most 15 digits either side of the point
/// and a two-digit exponent are finite, so every match parses.
pub(crate) const WHERE_PATTERN: &str = "^(ise_pos|ise_att|tv_att|tv_thr|max_pos|iae_pos|iae_att)<=-?[0-9]{1,15}(\\.[0-9]{1,15})?([eE][+-]?[0-9]{1,2})?(,(ise_pos|ise_att|tv_att|tv_thr|max_pos|iae_pos|iae_att)<=-?[0-9]{1,15}(\\.[0-9]{1,15})?([eE][+-]?[0-9]{1,2})?)*$";
/// `export?format=`: a format's name or extension in any case, ASCII
/// whitespace around it. Spelt out rather than `\s`, which is Unicode
/// whitespace in JSON Schema (U+FEFF too), in Python (U+0085 too) and in
/// Rust's `str::trim` (U+0085, not U+FEFF): checked first, so the server
/// takes exactly what the contract's pattern says.
pub(crate) const FORMAT_PATTERN: &str = "^[ \\t\\n\\v\\f\\r]*([jJ][sS][oO][nN]|[tT][oO][mM][lL]|[yY][aA][mM][lL]|[yY][mM][lL]|[cC]|[hH]|[rR][uU][sS][tT]|[rR][sS]|[mM][aA][tT][lL][aA][bB]|[mM]|[mM][aA][rR][kK][dD][oO][wW][nN]|[mM][dD]|[cC][sS][vV])[ \\t\\n\\v\\f\\r]*$";
static FORMAT_RE: std::sync::LazyLock<regex::Regex> =
    std::sync::LazyLock::new(|| regex::Regex::new(FORMAT_PATTERN).expect("format pattern"));
static PICK_RE: std::sync::LazyLock<regex::Regex> =
    std::sync::LazyLock::new(|| regex::Regex::new(PICK_PATTERN).expect("pick pattern"));
static WHERE_RE: std::sync::LazyLock<regex::Regex> =
    std::sync::LazyLock::new(|| regex::Regex::new(WHERE_PATTERN).expect("where pattern"));

/// A download name that is safe inside `filename="…"`.
fn safe_file_name(name: &str) -> String {
    let cleaned: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .take(128)
        .collect();
    let cleaned = cleaned.trim_start_matches('.').to_owned();
    if cleaned.is_empty() {
        "export".to_owned()
    } else {
        cleaned
    }
}

pub(crate) async fn job_export(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    ExportQueryParams(q): ExportQueryParams,
) -> Result<Response, ApiError> {
    let given = q.get("format").ok_or_else(|| {
        ApiError::bad_request(
            "missing_parameter",
            "the format query parameter is required",
        )
        .with_field("format")
    })?;
    // The contract's pattern, then the parser of `quadtune export --format`,
    // so that the URL takes the same spellings (any case, an extension such
    // as `h`; only ASCII whitespace around it, as the pattern says). The
    // engine is given the parsed format: nothing from the request reaches it.
    let format: Format = Some(given)
        .filter(|g| FORMAT_RE.is_match(g))
        .ok_or_else(|| UnknownFormat {
            given: given.to_owned(),
        })
        .and_then(str::parse::<Format>)
        .map_err(|e: UnknownFormat| {
            ApiError::bad_request("unknown_format", e.to_string()).with_field("format")
        })?;
    let allow_unvalidated = match q.get("allow_unvalidated") {
        None | Some("false") => false,
        Some("true") => true,
        Some(_) => {
            return Err(ApiError::bad_request(
                "invalid_parameter",
                "allow_unvalidated must be true or false",
            )
            .with_field("allow_unvalidated"));
        }
    };
    // A point of a trade-off run's front: `pick=knee|index:N|min:METRIC`,
    // `where=METRIC<=VALUE[,METRIC<=VALUE…]`. Checked here, so that a bad
    // rule is a 400 before the job is looked up.
    let conditions: Vec<String> = q
        .get("where")
        .map(|w| w.split(',').map(str::to_owned).collect())
        .unwrap_or_default();
    // The contract's patterns first: what they let through parses.
    for (name, pattern, form) in [
        ("pick", &*PICK_RE, "knee, index:N or min:METRIC"),
        ("where", &*WHERE_RE, "METRIC<=NUMBER[,METRIC<=NUMBER…]"),
    ] {
        if let Some(v) = q.get(name)
            && !pattern.is_match(v)
        {
            return Err(ApiError::bad_request(
                "invalid_parameter",
                format!(
                    "{name} must read {form}, METRIC one of {}",
                    <crate::tune::objective::Metric as crate::names::Named>::name_list()
                ),
            )
            .with_field(name));
        }
    }
    let pick = match q.get("pick") {
        Some(rule) => Some(Pick::parse(rule, &conditions).map_err(|e| {
            if e.field == "where" {
                // Well-formed, but conditions select among points of
                // min:METRIC only: unprocessable, as no_point is.
                ApiError::unprocessable("invalid_parameter", e.message).with_field("where")
            } else {
                let field = if e.field.starts_with("--where") {
                    "where"
                } else {
                    "pick"
                };
                ApiError::bad_request("invalid_parameter", e.to_string()).with_field(field)
            }
        })?),
        None if !conditions.is_empty() => {
            return Err(ApiError::unprocessable(
                "invalid_parameter",
                "where applies only with pick=min:METRIC",
            )
            .with_field("where"));
        }
        None => None,
    };
    let job = load_job(&state, &id).await?;
    require_succeeded(&job)?;
    let dir = job_dir(&state, &job).await?;
    let engine = state.engine.clone();
    let export = blocking("engine export", move || match &pick {
        Some(rule) => engine.export_pick(&dir, format, allow_unvalidated, rule),
        None => engine.export(&dir, format, allow_unvalidated),
    })
    .await?
    .map_err(|e| ApiError::engine(e, Some(&id), "exporting"))?;
    let content_type = HeaderValue::from_str(&export.content_type)
        .unwrap_or(HeaderValue::from_static("application/octet-stream"));
    let disposition = HeaderValue::from_str(&format!(
        "attachment; filename=\"{}\"",
        safe_file_name(&export.file_name)
    ))
    .unwrap_or(HeaderValue::from_static("attachment"));
    Ok((
        [
            (header::CONTENT_TYPE, content_type),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        export.body,
    )
        .into_response())
}

pub(crate) async fn job_history(
    State(state): AppStateRef,
    ApiPath(id): ApiPath<String>,
    _q: NoQueryParams,
) -> Result<Response, ApiError> {
    let job = load_job(&state, &id).await?;
    // As `result`: 409 until the job has finished (the history is written
    // at the end of a run); a failed or cancelled job serves the history it
    // left, if any.
    if !job.status.is_terminal() {
        require_succeeded(&job)?;
    }
    let dir = job_dir(&state, &job).await?;
    let engine = state.engine.clone();
    match blocking("engine history", move || engine.history_csv(&dir)).await? {
        Ok(csv) => Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], csv).into_response()),
        Err(e @ EngineError::NotServed(_)) => {
            Err(ApiError::engine(e, Some(&id), "reading the history"))
        }
        Err(e) if job.status == JobStatus::Succeeded => {
            Err(ApiError::engine(e, Some(&id), "reading the history"))
        }
        Err(_) => Err(ApiError::conflict(
            "no_result",
            format!("job {id} {} and left no history", job.status),
        )),
    }
}

pub(crate) async fn job_plot(
    State(state): AppStateRef,
    ApiPath((id, file)): ApiPath<(String, String)>,
    PlotQueryParams(q): PlotQueryParams,
) -> Result<Response, ApiError> {
    let names = state.engine.plot_names();
    let unknown = || {
        let known: Vec<String> = names.iter().map(|n| format!("{n}.png")).collect();
        ApiError::not_found(
            "unknown_plot",
            format!("no plot {file:?}; plots are {}", known.join(", ")),
        )
        .with_field("name")
    };
    let stem = file.strip_suffix(".png").ok_or_else(unknown)?;
    // The name used for the path is the engine's own static string, never the
    // request's.
    let name: &'static str = names
        .iter()
        .copied()
        .find(|n| *n == stem && is_identifier(n))
        .ok_or_else(unknown)?;
    let job = load_job(&state, &id).await?;
    // Plots are a succeeded job's, as its result is: the same 409 otherwise.
    require_succeeded(&job)?;
    let dir = job_dir(&state, &job).await?;
    let engine = state.engine.clone();
    let at = dir.clone();
    // A run directory that cannot be drawn from (tampered with, or
    // deleted meanwhile) has no such plot: the read below says so.
    if let Err(e) = blocking("drawing plots", move || engine.render_plots(&at)).await? {
        tracing::warn!("job {id}: cannot draw its plots: {e}");
    }
    let file = format!("{name}.png");
    let rel: Vec<String> = match q.get("scenario") {
        None => vec![file],
        Some(scenario) => {
            let plots = dir.join("plots");
            let entry = find_subdir(&plots, scenario)
                .await
                .and_then(|e| e.into_string().ok())
                .ok_or_else(|| {
                    ApiError::not_found(
                        "unknown_scenario",
                        format!("job {id} has no plots for a scenario {scenario:?}"),
                    )
                    .with_field("scenario")
                })?;
            vec!["plots".to_owned(), entry, file]
        }
    };
    let read = blocking("reading a plot", move || {
        let rel: Vec<&str> = rel.iter().map(String::as_str).collect();
        artefact::read(&dir, &rel)
    })
    .await?;
    match read {
        Ok(bytes) => Ok(([(header::CONTENT_TYPE, "image/png")], bytes).into_response()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(ApiError::not_found(
            "not_available",
            format!("job {id} has no such plot"),
        )),
        // Not a regular file inside the job's directory (a planted link).
        Err(e) => Err(ApiError::engine(
            EngineError::NotServed(e.to_string()),
            Some(&id),
            "reading a plot",
        )),
    }
}

/// The subdirectory of `dir` named `name`, as read from the disk: the path is
/// built from the directory entry, so no request string (`..`, `a/b`) can
/// point elsewhere.
async fn find_subdir(dir: &std::path::Path, name: &str) -> Option<std::ffi::OsString> {
    let mut entries = tokio::fs::read_dir(dir).await.ok()?;
    while let Ok(Some(entry)) = entries.next_entry().await {
        if entry.file_name() == std::ffi::OsStr::new(name)
            && entry.file_type().await.is_ok_and(|t| t.is_dir())
        {
            return Some(entry.file_name());
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_names_are_sanitised() {
        assert_eq!(safe_file_name("gains.h"), "gains.h");
        assert_eq!(safe_file_name("../../etc/passwd"), "_.._etc_passwd");
        assert_eq!(safe_file_name("a\"b\r\n.h"), "a_b__.h");
        assert_eq!(safe_file_name(""), "export");
    }
}

#[cfg(test)]
mod pattern_tests {
    use super::*;

    #[test]
    fn the_contract_has_the_patterns_the_server_checks() {
        let yaml = include_str!("../../../api/openapi.yaml");
        for p in [FORMAT_PATTERN, PICK_PATTERN, WHERE_PATTERN] {
            assert!(
                yaml.contains(&format!("pattern: '{p}'")),
                "{p} not in the contract"
            );
        }
        // Every spelling the pattern lets through is a format, and every
        // name and extension is let through, in any case, padded with ASCII
        // whitespace; other whitespace is not (`str::trim` would take
        // U+0085, JSON Schema's `\s` U+FEFF).
        for f in Format::ALL {
            for word in [f.name(), f.extension()] {
                for spelt in [
                    word.to_owned(),
                    word.to_ascii_uppercase(),
                    format!(" \t{word}\r\n\u{b}\u{c}"),
                ] {
                    assert!(FORMAT_RE.is_match(&spelt), "{spelt:?}");
                    assert_eq!(spelt.parse::<Format>().unwrap(), f, "{spelt:?}");
                }
            }
        }
        assert!(FORMAT_RE.is_match("YmL") && "YmL".parse::<Format>().is_ok());
        for bad in [
            "",
            " ",
            "pdf",
            "jsonx",
            "j son",
            "\u{85}json",
            "\u{feff}json",
            "json\u{a0}",
        ] {
            assert!(!FORMAT_RE.is_match(bad), "{bad:?}");
        }
        for m in <crate::tune::objective::Metric as crate::names::Named>::name_list().split(", ") {
            assert!(PICK_PATTERN.contains(m) && WHERE_PATTERN.contains(m), "{m}");
        }
        for ok in ["knee", "index:0", "index:999999999999999999", "min:tv_att"] {
            assert!(PICK_RE.is_match(ok), "{ok}");
            assert!(crate::tune::pareto::Pick::parse(ok, &[]).is_ok(), "{ok}");
        }
        for bad in [
            "",
            "knee\n",
            "index:+1",
            "index:",
            "min:TV_ATT",
            " knee",
            "á",
        ] {
            assert!(!PICK_RE.is_match(bad), "{bad:?}");
        }
        for ok in [
            "tv_att<=500",
            "tv_att<=-1.5e-12,max_pos<=999999999999999.999999999999999E99",
        ] {
            assert!(WHERE_RE.is_match(ok), "{ok}");
            let conds: Vec<String> = ok.split(',').map(str::to_owned).collect();
            assert!(
                crate::tune::pareto::Pick::parse("min:ise_pos", &conds).is_ok(),
                "{ok}"
            );
        }
        for bad in [
            "tv_att <= 5",
            "tv_att<=inf",
            "tv_att<=1e999",
            "tv_att<=5,",
            "tv_att<5",
        ] {
            assert!(!WHERE_RE.is_match(bad), "{bad:?}");
        }
    }
}
