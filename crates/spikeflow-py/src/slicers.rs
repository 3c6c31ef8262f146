//! Slicers by name, with the options and defaults of `spikeflow slice`.

use crate::err;
use adaptive_slice as asl;
use dvs_events::Resolution;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The options each method takes, for the message that refuses an unknown one.
const OPTIONS: &[(&str, &[&str])] = &[
    ("constant-time", &["interval_us"]),
    ("constant-count", &["count"]),
    ("area-event-number", &["area", "area_k"]),
    ("adaptive", &["samples", "hash"]),
    ("atsltd", &["samples"]),
    ("motion", &["displacement_px"]),
    ("at-times", &["times"]),
];

fn option<'py, T>(options: Option<&Bound<'py, PyDict>>, key: &str, default: T) -> PyResult<T>
where
    T: FromPyObjectOwned<'py>,
    for<'a> <T as FromPyObject<'a, 'py>>::Error: Into<PyErr>,
{
    let Some(v) = options.map(|o| o.get_item(key)).transpose()?.flatten() else {
        return Ok(default);
    };
    match v.extract::<T>() {
        Ok(x) => Ok(x),
        Err(e) => {
            let e: PyErr = e.into();
            Err(err(format!("slicer option {key}: {e}")))
        }
    }
}

/// The slicer `method` names, for a sensor of `res`.
pub fn build(
    method: &str,
    res: Resolution,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<Box<dyn asl::Slicer + Send>> {
    let known = OPTIONS
        .iter()
        .find(|(m, _)| *m == method)
        .ok_or_else(|| {
            let names: Vec<&str> = OPTIONS.iter().map(|(m, _)| *m).collect();
            err(format!(
                "unknown slicing method {method:?}; expected one of {}",
                names.join(", ")
            ))
        })?
        .1;
    if let Some(o) = options {
        for k in o.keys() {
            let k: String = k.extract()?;
            if !known.contains(&k.as_str()) {
                return Err(err(format!(
                    "{method} takes no option {k:?} (it takes {})",
                    known.join(", ")
                )));
            }
        }
    }
    let s: Box<dyn asl::Slicer + Send> = match method {
        "constant-time" => Box::new(
            asl::ConstantTime::new(option(options, "interval_us", 10_000i64)?).map_err(err)?,
        ),
        "constant-count" => {
            Box::new(asl::ConstantCount::new(option(options, "count", 5_000usize)?).map_err(err)?)
        }
        "area-event-number" => Box::new(
            asl::AreaEventNumber::new(
                res,
                option(options, "area", 32usize)?,
                option(options, "area_k", 700u32)?,
            )
            .map_err(err)?,
        ),
        "adaptive" => {
            let hash = match option(options, "hash", "paper".to_string())?.as_str() {
                "paper" => asl::dct::HashConfig::default(),
                "phash" => asl::dct::HashConfig {
                    block: asl::dct::Block::Lowest,
                    grid: Some(32),
                },
                other => {
                    return Err(err(format!(
                        "hash {other:?}: expected \"paper\" or \"phash\""
                    )));
                }
            };
            let cfg = asl::AdaptiveConfig {
                samples: option(options, "samples", 10usize)?,
                hash,
                ..Default::default()
            };
            Box::new(asl::Adaptive::new(res, cfg).map_err(err)?)
        }
        "atsltd" => {
            let cfg = asl::AtsltdConfig {
                samples: option(options, "samples", 10usize)?,
                ..Default::default()
            };
            Box::new(asl::Atsltd::new(res, cfg).map_err(err)?)
        }
        "motion" => {
            let cfg = asl::MotionConfig {
                displacement_px: option(options, "displacement_px", 1.0f64)?,
                ..Default::default()
            };
            Box::new(asl::Motion::new(res, cfg).map_err(err)?)
        }
        _ => {
            let times: Vec<i64> = option(options, "times", Vec::new())?;
            Box::new(asl::AtTimes::new(times).map_err(err)?)
        }
    };
    Ok(s)
}
