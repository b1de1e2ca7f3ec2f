//! Radio configuration (the `[radio]` table of a scenario) and its validation.

use serde::{Deserialize, Serialize};

use crate::NodeId;

/// Why a configuration or a fault timeline was rejected; every variant names the key path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RadioError {
    /// A number outside its allowed range (or NaN / infinite).
    #[error("{key}: {value} is invalid, expected {expected}")]
    Invalid {
        /// Key path, e.g. `radio.loss.p` or `faults[2].at`.
        key: String,
        /// The rejected value.
        value: f64,
        /// What the key accepts.
        expected: &'static str,
    },
    /// A partition lists the same node in two groups (or twice in one).
    #[error("{key}: node {node} is listed more than once")]
    NodeListedTwice {
        /// Key path, e.g. `faults[1].groups`.
        key: String,
        /// The node listed again.
        node: NodeId,
    },
}

impl RadioError {
    /// The key path the error is about.
    pub fn key(&self) -> &str {
        match self {
            RadioError::Invalid { key, .. } | RadioError::NodeListedTwice { key, .. } => key,
        }
    }
}

/// The radio: who hears a broadcast, after how long, and how reliably.
///
/// Missing keys take their [`Default`] values: range 3.0 m, fixed 2 ms latency, no loss, no
/// duplication, no bandwidth limit, queue limit 64 frames per directed link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RadioConfig {
    /// Communication radius `r_C` (m): a receiver at distance `<= range` from the sender hears it.
    pub range: f64,
    /// Optional distance-dependent loss between `inner` and `range`.
    pub loss_band: Option<LossBand>,
    /// One-way latency of a frame after it has left the sender's link queue.
    pub latency: Latency,
    /// Random loss per directed link.
    pub loss: Loss,
    /// Probability that a frame surviving the channel arrives twice.
    pub duplication: f64,
    /// Bandwidth of every directed link in bit/s; `None` is unlimited (no queueing).
    pub bandwidth_bps: Option<f64>,
    /// Frames per directed link not yet fully transmitted (including the one on the air) beyond
    /// which new frames are dropped; only used with `bandwidth_bps`.
    pub queue_limit: usize,
}

impl Default for RadioConfig {
    fn default() -> Self {
        RadioConfig {
            range: 3.0,
            loss_band: None,
            latency: Latency::Fixed { s: 0.002 },
            loss: Loss::None,
            duplication: 0.0,
            bandwidth_bps: None,
            queue_limit: 64,
        }
    }
}

/// Loss rising linearly with distance from 0 at `inner` to 1 at the outer radius `range`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossBand {
    /// Distance (m) up to which the band adds no loss; `0 <= inner < range`.
    pub inner: f64,
}

/// Latency distribution (seconds). Jitter is also the model's only source of reordering: two
/// frames on one link arrive out of order when the second draws a sufficiently shorter latency.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Latency {
    /// Always `s`.
    Fixed {
        /// Latency (s).
        s: f64,
    },
    /// Uniform on `[lo, hi]`.
    Uniform {
        /// Smallest latency (s).
        lo: f64,
        /// Largest latency (s).
        hi: f64,
    },
    /// Normal with `mean` and `std`, negative draws clipped to 0 (so the mean is slightly above
    /// `mean` when `std` is not small against it).
    Normal {
        /// Mean before clipping (s).
        mean: f64,
        /// Standard deviation (s).
        std: f64,
    },
}

/// Random loss of frames, per directed link.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Loss {
    /// No random loss.
    None,
    /// Each frame is lost independently with probability `p` (counted `lost_random`).
    Bernoulli {
        /// Loss probability.
        p: f64,
    },
    /// Two-state Markov chain per directed link, stepped once per frame reaching the channel;
    /// every link starts in the good state. A frame lost in the good state counts as
    /// `lost_random`, in the bad state as `lost_burst`. Bad-state runs have mean length
    /// `1 / p_bad_to_good` frames.
    GilbertElliott {
        /// Probability of moving from good to bad after a frame.
        p_good_to_bad: f64,
        /// Probability of moving from bad to good after a frame.
        p_bad_to_good: f64,
        /// Loss probability in the good state.
        loss_good: f64,
        /// Loss probability in the bad state.
        loss_bad: f64,
    },
}

impl RadioConfig {
    /// Checks every value; the error names the key path under `radio.`.
    pub fn validate(&self) -> Result<(), RadioError> {
        positive("radio.range", self.range)?;
        if let Some(band) = &self.loss_band {
            non_negative("radio.loss_band.inner", band.inner)?;
            if band.inner >= self.range {
                return Err(invalid(
                    "radio.loss_band.inner",
                    band.inner,
                    "a distance below radio.range",
                ));
            }
        }
        validate_latency("radio.latency", "at least radio.latency.lo", &self.latency)?;
        match self.loss {
            Loss::None => {}
            Loss::Bernoulli { p } => probability("radio.loss.p", p)?,
            Loss::GilbertElliott {
                p_good_to_bad,
                p_bad_to_good,
                loss_good,
                loss_bad,
            } => {
                probability("radio.loss.p_good_to_bad", p_good_to_bad)?;
                probability("radio.loss.p_bad_to_good", p_bad_to_good)?;
                probability("radio.loss.loss_good", loss_good)?;
                probability("radio.loss.loss_bad", loss_bad)?;
            }
        }
        probability("radio.duplication", self.duplication)?;
        if let Some(bw) = self.bandwidth_bps {
            positive("radio.bandwidth_bps", bw)?;
        }
        if self.queue_limit == 0 {
            return Err(invalid("radio.queue_limit", 0.0, "at least 1 frame"));
        }
        Ok(())
    }
}

/// Checks a latency distribution; errors name `<key>.s`, `<key>.lo`, ...; `hi_expected` is
/// what an error says `<key>.hi` below `<key>.lo` should have been.
pub(crate) fn validate_latency(
    key: &str,
    hi_expected: &'static str,
    latency: &Latency,
) -> Result<(), RadioError> {
    let sub = |k: &str| format!("{key}.{k}");
    match *latency {
        Latency::Fixed { s } => non_negative(&sub("s"), s)?,
        Latency::Uniform { lo, hi } => {
            non_negative(&sub("lo"), lo)?;
            non_negative(&sub("hi"), hi)?;
            if hi < lo {
                return Err(invalid(&sub("hi"), hi, hi_expected));
            }
        }
        Latency::Normal { mean, std } => {
            non_negative(&sub("mean"), mean)?;
            non_negative(&sub("std"), std)?;
        }
    }
    Ok(())
}

pub(crate) fn invalid(key: &str, value: f64, expected: &'static str) -> RadioError {
    RadioError::Invalid {
        key: key.to_owned(),
        value,
        expected,
    }
}

/// `value` in `[0, 1]` (NaN fails).
pub(crate) fn probability(key: &str, value: f64) -> Result<(), RadioError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(invalid(key, value, "a probability in [0, 1]"))
    }
}

/// `value` finite and `>= 0`.
pub(crate) fn non_negative(key: &str, value: f64) -> Result<(), RadioError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, value, "a finite value >= 0"))
    }
}

/// `value` finite and `> 0`.
pub(crate) fn positive(key: &str, value: f64) -> Result<(), RadioError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, value, "a finite value > 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key_of(config: RadioConfig) -> String {
        match config.validate() {
            Err(e) => e.key().to_owned(),
            Ok(()) => String::from("<accepted>"),
        }
    }

    #[test]
    fn default_is_valid_and_as_documented() {
        let c = RadioConfig::default();
        assert!(c.validate().is_ok());
        assert_eq!(c.range, 3.0);
        assert_eq!(c.latency, Latency::Fixed { s: 0.002 });
        assert_eq!(c.loss, Loss::None);
        assert_eq!(c.duplication, 0.0);
        assert_eq!(c.bandwidth_bps, None);
    }

    #[test]
    fn invalid_values_are_rejected_naming_their_key() {
        let d = RadioConfig::default;
        let cases = [
            (
                RadioConfig {
                    range: f64::NAN,
                    ..d()
                },
                "radio.range",
            ),
            (RadioConfig { range: -1.0, ..d() }, "radio.range"),
            (
                RadioConfig {
                    loss_band: Some(LossBand { inner: 3.0 }),
                    ..d()
                },
                "radio.loss_band.inner",
            ),
            (
                RadioConfig {
                    latency: Latency::Fixed { s: -0.001 },
                    ..d()
                },
                "radio.latency.s",
            ),
            (
                RadioConfig {
                    latency: Latency::Fixed { s: f64::NAN },
                    ..d()
                },
                "radio.latency.s",
            ),
            (
                RadioConfig {
                    latency: Latency::Uniform {
                        lo: 0.01,
                        hi: 0.005,
                    },
                    ..d()
                },
                "radio.latency.hi",
            ),
            (
                RadioConfig {
                    latency: Latency::Normal {
                        mean: 0.01,
                        std: -1.0,
                    },
                    ..d()
                },
                "radio.latency.std",
            ),
            (
                RadioConfig {
                    loss: Loss::Bernoulli { p: 1.5 },
                    ..d()
                },
                "radio.loss.p",
            ),
            (
                RadioConfig {
                    loss: Loss::Bernoulli { p: f64::NAN },
                    ..d()
                },
                "radio.loss.p",
            ),
            (
                RadioConfig {
                    loss: Loss::GilbertElliott {
                        p_good_to_bad: 0.1,
                        p_bad_to_good: -0.2,
                        loss_good: 0.0,
                        loss_bad: 1.0,
                    },
                    ..d()
                },
                "radio.loss.p_bad_to_good",
            ),
            (
                RadioConfig {
                    duplication: 2.0,
                    ..d()
                },
                "radio.duplication",
            ),
            (
                RadioConfig {
                    bandwidth_bps: Some(0.0),
                    ..d()
                },
                "radio.bandwidth_bps",
            ),
            (
                RadioConfig {
                    queue_limit: 0,
                    ..d()
                },
                "radio.queue_limit",
            ),
        ];
        for (config, key) in cases {
            assert_eq!(key_of(config), key);
        }
    }

    #[test]
    fn error_message_names_key_and_value() {
        let c = RadioConfig {
            loss: Loss::Bernoulli { p: 1.5 },
            ..RadioConfig::default()
        };
        let msg = c.validate().map_err(|e| e.to_string());
        assert_eq!(
            msg,
            Err(String::from(
                "radio.loss.p: 1.5 is invalid, expected a probability in [0, 1]"
            ))
        );
    }

    #[test]
    fn toml_tables_parse_with_defaults_for_missing_keys() {
        let c: RadioConfig = toml::from_str(
            r#"
            range = 4.5
            duplication = 0.01
            bandwidth_bps = 250000.0
            loss_band = { inner = 3.5 }
            latency = { kind = "normal", mean = 0.004, std = 0.001 }
            loss = { kind = "gilbert_elliott", p_good_to_bad = 0.01, p_bad_to_good = 0.3, loss_good = 0.0, loss_bad = 0.9 }
            "#,
        )
        .expect("valid radio table");
        assert!(c.validate().is_ok());
        assert_eq!(c.range, 4.5);
        assert_eq!(c.queue_limit, 64);
        assert_eq!(
            c.latency,
            Latency::Normal {
                mean: 0.004,
                std: 0.001
            }
        );
        let none: RadioConfig = toml::from_str("loss = { kind = \"none\" }").expect("none");
        assert_eq!(none.loss, Loss::None);
    }

    #[test]
    fn unknown_keys_are_rejected() {
        assert!(toml::from_str::<RadioConfig>("rnage = 3.0").is_err());
        assert!(
            toml::from_str::<RadioConfig>("latency = { kind = \"fixed\", s = 0.1, x = 1 }")
                .is_err()
        );
        assert!(toml::from_str::<RadioConfig>("latency = { kind = \"gamma\" }").is_err());
    }
}
