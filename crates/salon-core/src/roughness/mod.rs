//! The self-supervised roughness signal (paper §III-B, reference §3).
//!
//! `R = clip((Σ wᵢ · termᵢ − offset) / scale, clip_min, clip_max) + Σ post-clip terms`
//!
//! where a term is the Welch band power of one signal over `[f_min, f_max]`,
//! the mean absolute value of a signal, or the mean absolute first difference
//! over its last samples (the reference's shock "jerk", added after the clip).
//! Each signal can first be min–max normalised against dataset statistics, as
//! the reference does. `RoughnessConfig::reference_atv()` reproduces the
//! authors' ATV parameters number for number.

pub mod fit;
pub mod legged;
pub mod spectral;

use crate::error::{check_positive, CoreError, Result};
use serde::{Deserialize, Serialize};
use spectral::{Detrend, Integration, Welch};
use std::collections::BTreeMap;

/// A proprioceptive channel. Accelerations in m/s², rates in rad/s, shock travel in the sensor's unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Signal {
    Ax,
    Ay,
    Az,
    Wx,
    Wy,
    Wz,
    Shock,
}

impl Signal {
    pub const ALL: [Signal; 7] =
        [Signal::Ax, Signal::Ay, Signal::Az, Signal::Wx, Signal::Wy, Signal::Wz, Signal::Shock];
    /// The CSV column name.
    pub fn name(self) -> &'static str {
        match self {
            Signal::Ax => "ax",
            Signal::Ay => "ay",
            Signal::Az => "az",
            Signal::Wx => "wx",
            Signal::Wy => "wy",
            Signal::Wz => "wz",
            Signal::Shock => "shock",
        }
    }
    pub fn from_name(name: &str) -> Option<Signal> {
        Signal::ALL.into_iter().find(|s| s.name() == name)
    }
    fn index(self) -> usize {
        self as usize
    }
    pub fn is_shock(self) -> bool {
        self == Signal::Shock
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TermKind {
    /// Welch band power over `[f_min_hz, f_max_hz]`.
    BandPower,
    /// Mean of |x| over the window.
    MeanAbs,
    /// Mean of |x\[i\] − x\[i−1\]| over the last `last_s` seconds.
    MeanAbsDiff,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Term {
    pub signal: Signal,
    #[serde(default = "default_kind")]
    pub kind: TermKind,
    pub weight: f64,
    #[serde(default)]
    pub f_min_hz: f64,
    #[serde(default = "default_f_max")]
    pub f_max_hz: f64,
    /// For `mean_abs_diff`: how far back to look (seconds); 0 means the whole window.
    #[serde(default)]
    pub last_s: f64,
}

fn default_kind() -> TermKind {
    TermKind::BandPower
}
fn default_f_max() -> f64 {
    f64::INFINITY
}

impl Term {
    pub fn band(signal: Signal, weight: f64, f_min_hz: f64, f_max_hz: f64) -> Term {
        Term { signal, kind: TermKind::BandPower, weight, f_min_hz, f_max_hz, last_s: 0.0 }
    }
}

/// Per-signal min–max normalisation: `(x − min) / (max − min) − centre`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalisation {
    pub min: f64,
    pub max: f64,
    #[serde(default)]
    pub centre: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoughnessConfig {
    /// Length of the analysis window (seconds). Reference: 1.
    pub window_s: f64,
    /// One roughness value every `hop_s` seconds. The reference emits one per IMU message (0.01 s).
    pub hop_s: f64,
    /// Nominal IMU rate (Hz); windows hold `round(window_s · rate)` samples. Reference: 100 (assumed).
    pub imu_rate_hz: f64,
    /// Nominal shock-travel rate (Hz). Reference: 50.
    pub shock_rate_hz: f64,
    /// Welch segment length (seconds); the reference uses one segment per window.
    pub segment_s: f64,
    /// Fraction of a segment shared with the next (SciPy default 0.5).
    pub overlap: f64,
    pub detrend: Detrend,
    pub integration: Integration,
    /// A window whose largest sample gap exceeds this many nominal sample periods is skipped.
    pub max_gap_periods: f64,
    pub terms: Vec<Term>,
    /// Terms added after the clip (the reference's shock jerk).
    pub post_clip_terms: Vec<Term>,
    pub offset: f64,
    pub scale: f64,
    pub clip_min: f64,
    pub clip_max: f64,
    /// Per-signal min–max normalisation applied before any term. An empty
    /// table (`normalise = {}`) uses raw values; leaving it out keeps the
    /// reference ATV statistics.
    pub normalise: BTreeMap<Signal, Normalisation>,
}

impl Default for RoughnessConfig {
    fn default() -> Self {
        RoughnessConfig::reference_atv()
    }
}

impl RoughnessConfig {
    /// The authors' ATV parameters (reference §3.1, `cost_publisher_updated.py`).
    pub fn reference_atv() -> RoughnessConfig {
        let norm = |min: f64, max: f64, centre: f64| Normalisation { min, max, centre };
        RoughnessConfig {
            window_s: 1.0,
            hop_s: 0.1,
            imu_rate_hz: 100.0,
            shock_rate_hz: 50.0,
            segment_s: 1.0,
            overlap: 0.5,
            detrend: Detrend::Constant,
            integration: Integration::Simpson,
            max_gap_periods: 5.0,
            terms: vec![
                Term::band(Signal::Az, 1.0, 2.0, 30.0),
                Term::band(Signal::Ax, 0.6, 0.0, 22.0),
                Term::band(Signal::Ay, 0.7, 9.0, 13.0),
                Term {
                    signal: Signal::Wx,
                    kind: TermKind::MeanAbs,
                    weight: 0.1,
                    f_min_hz: 0.0,
                    f_max_hz: f64::INFINITY,
                    last_s: 0.0,
                },
                Term::band(Signal::Shock, 0.5, 0.0, 46.0),
            ],
            post_clip_terms: vec![Term {
                signal: Signal::Shock,
                kind: TermKind::MeanAbsDiff,
                weight: 1.0,
                f_min_hz: 0.0,
                f_max_hz: f64::INFINITY,
                last_s: 0.6,
            }],
            offset: 0.002474401263335543,
            scale: 0.09220535518703862 * 0.6 - 0.002474401263335543,
            clip_min: 0.0,
            clip_max: 1.0,
            normalise: BTreeMap::from([
                (Signal::Ax, norm(-16.9693, 16.1575, 0.0)),
                (Signal::Ay, norm(-20.0085, 37.1976, 0.0)),
                (Signal::Az, norm(-4.09019, 23.6886, 0.0)),
                (Signal::Wx, norm(-0.55541, 0.58823, 0.5)),
                (Signal::Wy, norm(-0.64367, 0.59558, 0.5)),
                (Signal::Wz, norm(-0.54406, 0.65603, 0.0)),
                // Rear-left shock travel (inches).
                (Signal::Shock, norm(4.366, 6.920, 0.0)),
            ]),
        }
    }

    /// Vertical-acceleration band power only, no normalisation: a plain
    /// starting point for a robot without the ATV's statistics.
    pub fn vertical_only(f_min_hz: f64, f_max_hz: f64, scale: f64) -> RoughnessConfig {
        RoughnessConfig {
            terms: vec![Term::band(Signal::Az, 1.0, f_min_hz, f_max_hz)],
            post_clip_terms: vec![],
            offset: 0.0,
            scale,
            normalise: BTreeMap::new(),
            ..RoughnessConfig::reference_atv()
        }
    }

    fn normalisation(&self, s: Signal) -> Option<Normalisation> {
        self.normalise.get(&s).copied()
    }

    pub fn rate_hz(&self, s: Signal) -> f64 {
        if s.is_shock() {
            self.shock_rate_hz
        } else {
            self.imu_rate_hz
        }
    }

    /// Samples per window for a signal.
    pub fn window_samples(&self, s: Signal) -> usize {
        (self.window_s * self.rate_hz(s)).round() as usize
    }

    fn segment_samples(&self, s: Signal) -> usize {
        (self.segment_s * self.rate_hz(s)).round() as usize
    }

    /// The signals any term reads.
    pub fn signals(&self) -> Vec<Signal> {
        let mut v: Vec<Signal> = self.terms.iter().chain(&self.post_clip_terms).map(|t| t.signal).collect();
        v.sort();
        v.dedup();
        v
    }

    pub fn validate(&self) -> Result<()> {
        check_positive("roughness.window_s", self.window_s)?;
        check_positive("roughness.hop_s", self.hop_s)?;
        check_positive("roughness.imu_rate_hz", self.imu_rate_hz)?;
        check_positive("roughness.shock_rate_hz", self.shock_rate_hz)?;
        check_positive("roughness.segment_s", self.segment_s)?;
        check_positive("roughness.scale", self.scale)?;
        check_positive("roughness.max_gap_periods", self.max_gap_periods)?;
        if !(0.0..1.0).contains(&self.overlap) {
            return Err(CoreError::config("roughness.overlap", "must lie in [0, 1)"));
        }
        if self.segment_s > self.window_s + 1e-9 {
            return Err(CoreError::config("roughness.segment_s", "a Welch segment cannot be longer than the window"));
        }
        if !(self.clip_min < self.clip_max) {
            return Err(CoreError::config("roughness.clip_min", "must be below clip_max"));
        }
        if self.terms.is_empty() {
            return Err(CoreError::config("roughness.terms", "at least one term is needed"));
        }
        for (i, t) in self.terms.iter().chain(&self.post_clip_terms).enumerate() {
            let field = format!("roughness.terms[{i}]");
            if !t.weight.is_finite() {
                return Err(CoreError::config(&field, "weight must be finite"));
            }
            if t.kind == TermKind::BandPower && !(t.f_min_hz >= 0.0 && t.f_min_hz <= t.f_max_hz) {
                return Err(CoreError::config(
                    &field,
                    format!("band [{}, {}] Hz is empty or negative", t.f_min_hz, t.f_max_hz),
                ));
            }
            if !(t.last_s >= 0.0) {
                return Err(CoreError::config(&field, "last_s must be ≥ 0"));
            }
        }
        for s in self.signals() {
            if let Some(n) = self.normalisation(s) {
                if !(n.max > n.min) {
                    return Err(CoreError::config(&format!("roughness.normalise.{}", s.name()), "max must exceed min"));
                }
            }
            if self.segment_samples(s) < 2 {
                return Err(CoreError::config(
                    "roughness.segment_s",
                    format!("gives fewer than 2 samples for `{}`", s.name()),
                ));
            }
        }
        Ok(())
    }
}

/// One window's worth of samples per signal, already checked for gaps.
#[derive(Debug, Clone, Default)]
pub struct WindowSamples {
    samples: [Vec<f64>; 7],
}

impl WindowSamples {
    pub fn get(&self, s: Signal) -> &[f64] {
        &self.samples[s.index()]
    }
    pub fn set(&mut self, s: Signal, values: Vec<f64>) {
        self.samples[s.index()] = values;
    }
}

/// Computes roughness from windows. Holds one FFT plan per rate.
#[derive(Debug)]
pub struct RoughnessModel {
    config: RoughnessConfig,
    imu_welch: Welch,
    shock_welch: Welch,
}

impl RoughnessModel {
    pub fn new(config: RoughnessConfig) -> Result<RoughnessModel> {
        config.validate()?;
        let welch = |s: Signal| {
            let n = config.segment_samples(s);
            Welch::new(n, ((n as f64) * config.overlap).floor() as usize, config.detrend)
        };
        Ok(RoughnessModel { imu_welch: welch(Signal::Az)?, shock_welch: welch(Signal::Shock)?, config })
    }

    pub fn config(&self) -> &RoughnessConfig {
        &self.config
    }

    fn normalised(&self, s: Signal, raw: &[f64]) -> Vec<f64> {
        match self.config.normalisation(s) {
            Some(n) => raw.iter().map(|x| (x - n.min) / (n.max - n.min) - n.centre).collect(),
            None => raw.to_vec(),
        }
    }

    /// The value of one term on (normalised) samples.
    pub fn term_value(&self, term: &Term, x: &[f64]) -> Result<f64> {
        let rate = self.config.rate_hz(term.signal);
        match term.kind {
            TermKind::BandPower => {
                let welch = if term.signal.is_shock() { &self.shock_welch } else { &self.imu_welch };
                Ok(welch.psd(x, rate)?.band_power(term.f_min_hz, term.f_max_hz, self.config.integration))
            }
            TermKind::MeanAbs => {
                if x.is_empty() {
                    return Err(CoreError::TooShort {
                        what: format!("`{}` window", term.signal.name()),
                        needed: 1,
                        got: 0,
                    });
                }
                Ok(x.iter().map(|v| v.abs()).sum::<f64>() / x.len() as f64)
            }
            TermKind::MeanAbsDiff => {
                let n = if term.last_s > 0.0 { ((term.last_s * rate).round() as usize).min(x.len()) } else { x.len() };
                let tail = &x[x.len() - n..];
                if tail.len() < 2 {
                    return Err(CoreError::TooShort {
                        what: format!("`{}` difference", term.signal.name()),
                        needed: 2,
                        got: tail.len(),
                    });
                }
                Ok(tail.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>() / (tail.len() - 1) as f64)
            }
        }
    }

    /// Roughness of one window.
    pub fn roughness(&self, window: &WindowSamples) -> Result<f64> {
        let mut normalised: [Option<Vec<f64>>; 7] = Default::default();
        for s in self.config.signals() {
            let raw = window.get(s);
            let needed = self.config.window_samples(s);
            if raw.len() < needed {
                return Err(CoreError::TooShort { what: format!("`{}` window", s.name()), needed, got: raw.len() });
            }
            crate::error::check_finite(&format!("`{}` samples", s.name()), raw.iter().copied())?;
            normalised[s.index()] = Some(self.normalised(s, &raw[raw.len() - needed..]));
        }
        let value_of = |t: &Term| -> Result<f64> {
            let x = normalised[t.signal.index()].as_deref().unwrap_or(&[]);
            Ok(t.weight * self.term_value(t, x)?)
        };
        let mut sum = 0.0;
        for t in &self.config.terms {
            sum += value_of(t)?;
        }
        let c = &self.config;
        let mut r = ((sum - c.offset) / c.scale).clamp(c.clip_min, c.clip_max);
        for t in &c.post_clip_terms {
            r += value_of(t)?;
        }
        Ok(r)
    }
}

/// A time-stamped proprioceptive sample of one signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub stamp_ns: i64,
    pub value: f64,
}

/// Why a window produced no value.
#[derive(Debug, Clone, PartialEq)]
pub enum WindowSkip {
    /// Not enough samples yet (start of the stream).
    Filling,
    /// A gap larger than `max_gap_periods` inside the window.
    Gap { signal: Signal, gap_s: f64 },
}

/// Streaming windows over live samples: push samples in time order, ask for
/// the window ending at a time.
#[derive(Debug, Clone)]
pub struct SampleHistory {
    buffers: [Vec<Sample>; 7],
    capacity: [usize; 7],
}

impl SampleHistory {
    pub fn new(config: &RoughnessConfig) -> SampleHistory {
        let mut capacity = [0; 7];
        for s in Signal::ALL {
            // Two windows of history: enough to build any window ending in the recent past.
            capacity[s.index()] = 2 * config.window_samples(s) + 8;
        }
        SampleHistory { buffers: Default::default(), capacity }
    }

    /// Appends a sample. Out-of-order or non-finite samples are refused and nothing is stored.
    pub fn push(&mut self, signal: Signal, sample: Sample) -> Result<()> {
        if !sample.value.is_finite() {
            return Err(CoreError::NonFinite {
                what: format!("`{}` sample at {} ns", signal.name(), sample.stamp_ns),
                index: 0,
            });
        }
        let buf = &mut self.buffers[signal.index()];
        if let Some(last) = buf.last() {
            if sample.stamp_ns < last.stamp_ns {
                return Err(CoreError::TimeBackwards {
                    what: format!("`{}` samples", signal.name()),
                    previous_ns: last.stamp_ns,
                    stamp_ns: sample.stamp_ns,
                });
            }
        }
        buf.push(sample);
        // Drop old samples in batches so pushing stays amortised O(1).
        let cap = self.capacity[signal.index()];
        if buf.len() > 2 * cap {
            buf.drain(..buf.len() - cap);
        }
        Ok(())
    }

    pub fn latest_stamp_ns(&self, signal: Signal) -> Option<i64> {
        self.buffers[signal.index()].last().map(|s| s.stamp_ns)
    }

    /// The samples of the window ending at `end_ns`.
    pub fn window(&self, config: &RoughnessConfig, end_ns: i64) -> std::result::Result<WindowSamples, WindowSkip> {
        window_at(config, |s| Some(&self.buffers[s.index()][..]), end_ns)
    }
}

/// The window ending at `end_ns`: for each signal the config reads, the last
/// `window_samples` samples at or before `end_ns`, refused if they do not reach
/// `end_ns` or contain a gap longer than `max_gap_periods` sample periods.
pub fn window_at<'a>(
    config: &RoughnessConfig,
    stream: impl Fn(Signal) -> Option<&'a [Sample]>,
    end_ns: i64,
) -> std::result::Result<WindowSamples, WindowSkip> {
    let mut out = WindowSamples::default();
    for s in config.signals() {
        let n = config.window_samples(s);
        let buf = stream(s).unwrap_or(&[]);
        let upto = buf.partition_point(|x| x.stamp_ns <= end_ns);
        if upto < n || n == 0 {
            return Err(WindowSkip::Filling);
        }
        let samples = &buf[upto - n..upto];
        let period_ns = 1e9 / config.rate_hz(s);
        let mut worst = (end_ns - samples[n - 1].stamp_ns) as f64;
        for w in samples.windows(2) {
            worst = worst.max((w[1].stamp_ns - w[0].stamp_ns) as f64);
        }
        if worst > config.max_gap_periods * period_ns {
            return Err(WindowSkip::Gap { signal: s, gap_s: worst * 1e-9 });
        }
        out.set(s, samples.iter().map(|x| x.value).collect());
    }
    Ok(out)
}

/// One roughness value for the window ending at `end_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoughnessSample {
    pub end_ns: i64,
    pub start_ns: i64,
    pub roughness: f64,
}

/// Checks recorded streams for the signals a config needs (present, in time
/// order, long enough) and returns the first and last window end times they allow.
pub fn check_streams(config: &RoughnessConfig, streams: &[(Signal, Vec<Sample>)]) -> Result<(i64, i64)> {
    let mut first_ns = i64::MIN;
    let mut last_ns = i64::MAX;
    for s in config.signals() {
        let Some((_, samples)) = streams.iter().find(|(sig, _)| *sig == s) else {
            return Err(CoreError::Empty(format!("roughness needs signal `{}`, which the input lacks", s.name())));
        };
        for (i, w) in samples.windows(2).enumerate() {
            if w[1].stamp_ns < w[0].stamp_ns {
                return Err(CoreError::TimeBackwards {
                    what: format!("`{}` samples (index {})", s.name(), i + 1),
                    previous_ns: w[0].stamp_ns,
                    stamp_ns: w[1].stamp_ns,
                });
            }
        }
        crate::error::check_finite(&format!("`{}` samples", s.name()), samples.iter().map(|x| x.value))?;
        let n = config.window_samples(s);
        if samples.len() < n || n == 0 {
            return Err(CoreError::TooShort {
                what: format!("`{}` recording", s.name()),
                needed: n,
                got: samples.len(),
            });
        }
        first_ns = first_ns.max(samples[n - 1].stamp_ns);
        last_ns = last_ns.min(samples[samples.len() - 1].stamp_ns);
    }
    Ok((first_ns, last_ns))
}

fn stream_of(streams: &[(Signal, Vec<Sample>)], s: Signal) -> Option<&[Sample]> {
    streams.iter().find(|(sig, _)| *sig == s).map(|(_, v)| &v[..])
}

/// The first multiple of `step` at or after `t`: window ends sit on a fixed
/// grid of the hop (1.0 s, 1.1 s, …), whatever the first sample's time.
pub fn align_up(t: i64, step: i64) -> i64 {
    t.div_euclid(step) * step + if t.rem_euclid(step) == 0 { 0 } else { step }
}

/// Offline batch: all windows of recorded streams, one every `hop_s`.
/// Returns the values and the number of windows skipped for gaps.
pub fn roughness_series(
    model: &RoughnessModel,
    streams: &[(Signal, Vec<Sample>)],
) -> Result<(Vec<RoughnessSample>, usize)> {
    let config = model.config();
    let (first_ns, last_ns) = check_streams(config, streams)?;
    let hop_ns = ((config.hop_s * 1e9).round() as i64).max(1);
    let window_ns = (config.window_s * 1e9).round() as i64;
    let mut out = vec![];
    let mut skipped = 0;
    let mut end_ns = align_up(first_ns, hop_ns);
    while end_ns <= last_ns {
        match window_at(config, |s| stream_of(streams, s), end_ns) {
            Ok(w) => {
                out.push(RoughnessSample { end_ns, start_ns: end_ns - window_ns, roughness: model.roughness(&w)? })
            }
            Err(_) => skipped += 1,
        }
        end_ns += hop_ns;
    }
    Ok((out, skipped))
}

/// The windows ending at given times (for fitting against annotations);
/// `None` where a window cannot be formed.
pub fn windows_at_times(
    config: &RoughnessConfig,
    streams: &[(Signal, Vec<Sample>)],
    ends_ns: &[i64],
) -> Result<Vec<Option<WindowSamples>>> {
    check_streams(config, streams)?;
    Ok(ends_ns.iter().map(|&t| window_at(config, |s| stream_of(streams, s), t).ok()).collect())
}

#[cfg(test)]
mod tests;
