//! `report.html`: the template (`report.html` beside this file) rendered with the run's
//! figures. Numbers are formatted in the template with three filters: `fixed(d)` (d
//! decimals), `signed(d)` (with a sign) and `num` (as Rust prints it: 1, 0.5).

use anyhow::{Context, Result};

const TEMPLATE: &str = include_str!("report.html");

/// Renders the report from `context` (the figures the template names).
pub(crate) fn render(context: &serde_json::Value) -> Result<String> {
    let mut env = minijinja::Environment::new();
    env.set_undefined_behavior(minijinja::UndefinedBehavior::Strict);
    env.add_filter("fixed", |v: f64, digits: usize| format!("{v:.digits$}"));
    env.add_filter("signed", |v: f64, digits: usize| format!("{v:+.digits$}"));
    env.add_filter("num", |v: f64| format!("{v}"));
    env.add_template("report.html", TEMPLATE)
        .context("the report's template")?;
    let html = env
        .get_template("report.html")
        .and_then(|t| t.render(context))
        .context("rendering the report")?;
    Ok(html + "\n")
}
