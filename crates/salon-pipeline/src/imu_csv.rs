//! Reading proprioceptive CSV files: a header naming `time` (seconds) and any
//! of `ax ay az wx wy wz shock`. Other columns are ignored. An empty cell means
//! "no sample of that signal at this time", so signals at different rates can
//! share one file.

use anyhow::{bail, Context, Result};
use salon_core::roughness::{Sample, Signal};
use std::path::Path;

#[derive(Debug)]
pub struct ImuCsv {
    pub streams: Vec<(Signal, Vec<Sample>)>,
    pub rows: usize,
}

fn seconds_to_ns(t: f64) -> i64 {
    (t * 1e9).round() as i64
}

pub fn parse(text: &str, origin: &str) -> Result<ImuCsv> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else { bail!("{origin}: the file is empty") };
    let names: Vec<String> = header.split(',').map(|s| s.trim().to_ascii_lowercase()).collect();
    let Some(time_col) = names.iter().position(|n| n == "time") else {
        bail!("{origin}: the header has no `time` column (found: {})", names.join(", "))
    };
    let columns: Vec<(usize, Signal)> =
        names.iter().enumerate().filter_map(|(i, n)| Signal::from_name(n).map(|s| (i, s))).collect();
    if columns.is_empty() {
        bail!("{origin}: the header names none of ax, ay, az, wx, wy, wz, shock");
    }
    let mut streams: Vec<(Signal, Vec<Sample>)> = columns.iter().map(|&(_, s)| (s, vec![])).collect();
    let mut rows = 0;
    let mut last_time: Option<(f64, usize)> = None;
    for (index, line) in lines {
        let line_no = index + 1;
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let cell = |i: usize| cells.get(i).copied().unwrap_or("");
        let t: f64 = cell(time_col)
            .parse()
            .with_context(|| format!("{origin}:{line_no}: `time` is not a number: {:?}", cell(time_col)))?;
        if !t.is_finite() {
            bail!("{origin}:{line_no}: `time` is not finite");
        }
        if let Some((previous, previous_line)) = last_time {
            if t < previous {
                bail!("{origin}:{line_no}: time goes backwards ({t} s after {previous} s on line {previous_line})");
            }
        }
        last_time = Some((t, line_no));
        for ((col, signal), (_, stream)) in columns.iter().zip(streams.iter_mut()) {
            let text = cell(*col);
            if text.is_empty() {
                continue;
            }
            let value: f64 = text
                .parse()
                .with_context(|| format!("{origin}:{line_no}: `{}` is not a number: {text:?}", signal.name()))?;
            if !value.is_finite() {
                bail!("{origin}:{line_no}: `{}` is not finite ({text})", signal.name());
            }
            stream.push(Sample { stamp_ns: seconds_to_ns(t), value });
        }
        rows += 1;
    }
    Ok(ImuCsv { streams, rows })
}

pub fn read(path: &Path) -> Result<ImuCsv> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    parse(&text, &path.display().to_string())
}

/// Median sample rate of a stream (Hz), if it has at least two distinct stamps.
pub fn median_rate_hz(samples: &[Sample]) -> Option<f64> {
    let mut dts: Vec<i64> = samples.windows(2).map(|w| w[1].stamp_ns - w[0].stamp_ns).filter(|&d| d > 0).collect();
    if dts.is_empty() {
        return None;
    }
    dts.sort_unstable();
    Some(1e9 / dts[dts.len() / 2] as f64)
}

/// `time,value` annotation files (the second column may have any name).
pub fn read_labels(path: &Path) -> Result<Vec<(i64, f64)>> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {origin}"))?;
    let mut out = vec![];
    for (index, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() < 2 {
            bail!("{origin}:{}: expected `time,label`", index + 1);
        }
        let t: f64 = cells[0].parse().with_context(|| format!("{origin}:{}: time is not a number", index + 1))?;
        let v: f64 = cells[1].parse().with_context(|| format!("{origin}:{}: label is not a number", index + 1))?;
        if !(0.0..=1.0).contains(&v) {
            bail!("{origin}:{}: label {v} is outside [0, 1]", index + 1);
        }
        out.push((seconds_to_ns(t), v));
    }
    if out.is_empty() {
        bail!("{origin}: no labels");
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_columns_in_any_order_with_gaps_for_slower_signals() {
        let r = parse("time,az,foo,shock\n0.00,9.8,x,1\n0.01,9.9,y,\n0.02,9.7,z,2\n", "t").unwrap();
        assert_eq!(r.rows, 3);
        let az = &r.streams.iter().find(|(s, _)| *s == Signal::Az).unwrap().1;
        let shock = &r.streams.iter().find(|(s, _)| *s == Signal::Shock).unwrap().1;
        assert_eq!(az.len(), 3);
        assert_eq!(shock.len(), 2);
        assert_eq!(shock[1].stamp_ns, 20_000_000);
        assert_eq!(median_rate_hz(az).map(|r| r.round()), Some(100.0));
    }

    #[test]
    fn bad_files_get_errors_naming_the_line() {
        let e = parse("t,az\n0,1\n", "f.csv").unwrap_err().to_string();
        assert!(e.contains("no `time` column"), "{e}");
        let e = parse("time,az\n0,1\n0.01,abc\n", "f.csv").unwrap_err().to_string();
        assert!(e.contains("f.csv:3") && e.contains("az"), "{e}");
        let e = parse("time,az\n0.02,1\n0.01,1\n", "f.csv").unwrap_err().to_string();
        assert!(e.contains("backwards") && e.contains("f.csv:3"), "{e}");
        let e = parse("time,az\n0,NaN\n", "f.csv").unwrap_err().to_string();
        assert!(e.contains("not finite"), "{e}");
        assert!(parse("", "f.csv").is_err());
        assert!(parse("time,speed\n0,1\n", "f.csv").is_err());
    }
}
