//! A tiny, exact synthetic stream: bright bars sliding over a dark sensor at constant
//! speeds, plus uniform noise events. Each bar edge crossing a pixel centre emits one event
//! at the exact crossing time (ON at the leading edge, OFF at the trailing edge), and
//! gray frames show the bars. It lives here so that the crates below `dvs-sim` (which
//! depends on this one) test and bench on exact data with no download, and so that
//! `spikeflow demo --formats` has a stream to write in every format.

use crate::buffer::EventBuffer;
use crate::types::{Event, Frame, Polarity, Resolution};
use ndarray::Array2;

/// SplitMix64: a small seeded generator (the crate needs nothing stronger).
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// One vertical bar moving horizontally: rows `y0..y1`, width `w` px, speed `v` px/s
/// (either sign), left edge at `x0` at time 0.
#[derive(Debug, Clone, Copy)]
struct Bar {
    y0: u16,
    y1: u16,
    w: f64,
    v: f64,
    x0: f64,
}

/// The stream: events in time order, frames every `frame_us`, all seeded.
#[derive(Debug, Clone)]
pub struct MovingBars {
    pub resolution: Resolution,
    pub events: EventBuffer,
    pub frames: Vec<Frame>,
}

/// Generates `duration_us` of moving bars with `noise_rate` noise events per pixel per
/// second. Deterministic for a given seed.
pub fn moving_bars(
    res: Resolution,
    duration_us: i64,
    noise_rate: f64,
    frame_us: i64,
    seed: u64,
) -> MovingBars {
    let mut rng = SplitMix64(seed);
    let (w, h) = (res.width as f64, res.height as f64);
    let bars: Vec<Bar> = (0..3)
        .map(|k| {
            let y0 = (h * (0.1 + 0.3 * k as f64)) as u16;
            let y1 = ((y0 as f64 + h * 0.2) as u16).min(res.height);
            let speed = (40.0 + 160.0 * rng.next_f64()) * if k % 2 == 0 { 1.0 } else { -1.0 };
            Bar {
                y0,
                y1,
                w: 4.0 + 8.0 * rng.next_f64(),
                v: speed,
                x0: rng.next_f64() * w,
            }
        })
        .collect();
    let dur = duration_us as f64 * 1e-6;
    let mut ev: Vec<Event> = Vec::new();
    for b in &bars {
        // Pixel centre x + 0.5 is crossed by the leading edge at t with
        // lead(t) = x0 + w + v t (v > 0) or x0 + v t (v < 0), positions wrapping around.
        let span = w + b.w;
        for (edge, on) in [(b.w, true), (0.0, false)] {
            let (lead_off, pol) = if b.v > 0.0 {
                (edge, on)
            } else {
                (b.w - edge, on)
            };
            for x in 0..res.width {
                let c = x as f64 + 0.5;
                // Solve (x0 + lead_off + v t) mod span == c for t in [0, dur).
                let mut t = ((c - b.x0 - lead_off) / b.v).rem_euclid(span / b.v.abs());
                while t < dur {
                    let tu = (t * 1e6).round() as i64;
                    for y in b.y0..b.y1 {
                        ev.push(Event {
                            t: tu,
                            x,
                            y,
                            polarity: Polarity::from_bool(pol),
                        });
                    }
                    t += span / b.v.abs();
                }
            }
        }
    }
    let n_noise = (noise_rate * res.pixels() as f64 * dur).round() as usize;
    for _ in 0..n_noise {
        ev.push(Event {
            t: (rng.next_f64() * duration_us as f64) as i64,
            x: (rng.next_u64() % res.width as u64) as u16,
            y: (rng.next_u64() % res.height as u64) as u16,
            polarity: Polarity::from_bool(rng.next_u64() & 1 == 1),
        });
    }
    ev.sort_by_key(|e| (e.t, e.y, e.x));
    let frames = (0..)
        .map(|i| i * frame_us.max(1))
        .take_while(|&t| t < duration_us)
        .map(|t| {
            let ts = t as f64 * 1e-6;
            let mut img = Array2::<u8>::from_elem((res.height as usize, res.width as usize), 40);
            for b in &bars {
                let left = (b.x0 + b.v * ts).rem_euclid(w + b.w);
                for x in 0..res.width as usize {
                    let c = x as f64 + 0.5;
                    let inside = (c - left).rem_euclid(w + b.w) < b.w;
                    if inside {
                        for y in b.y0 as usize..b.y1 as usize {
                            img[[y, x]] = 200;
                        }
                    }
                }
            }
            Frame {
                t,
                exposure: None,
                image: img,
            }
        })
        .collect();
    MovingBars {
        resolution: res,
        events: ev.into_iter().collect(),
        frames,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_ordered_and_on_sensor() {
        let r = Resolution::new(64, 48);
        let a = moving_bars(r, 200_000, 0.5, 40_000, 7);
        let b = moving_bars(r, 200_000, 0.5, 40_000, 7);
        let c = moving_bars(r, 200_000, 0.5, 40_000, 8);
        assert_eq!(a.events, b.events);
        assert_ne!(a.events, c.events);
        assert!(a.events.len() > 1000);
        a.events
            .check_order(std::path::Path::new("<synthetic>"))
            .unwrap();
        a.events
            .check_bounds(std::path::Path::new("<synthetic>"), r)
            .unwrap();
        assert_eq!(a.frames.len(), 5);
        let on = a.events.as_slice().count_on() as f64 / a.events.len() as f64;
        assert!((0.4..0.6).contains(&on), "ON share {on}");
    }
}
