//! The training curve of a run as a picture (`RUN/training_curve.png`): per epoch the
//! mean training NLL and the validation NLL, beside the validation split's best constant
//! cost and, once scored, the held-out NLL beside the held-out split's best constant and
//! handcrafted map.

use super::trainer::EpochReport;
use crate::figure::{LinePlot, Series};

const TRAIN: [u8; 3] = [31, 119, 180];
const VALIDATION: [u8; 3] = [214, 39, 40];
const HELD_OUT: [u8; 3] = [44, 160, 44];
const HANDCRAFTED: [u8; 3] = [148, 103, 189];

/// The held-out split's NLLs the curve ends beside: the kept weights', the best constant
/// cost's and, when the data have its channels, the handcrafted map's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeldOutNll {
    pub learned: f64,
    pub best_constant: f64,
    pub handcrafted: Option<f64>,
}

/// The training curve of `architecture`'s run: `epochs` as [`super::Trainer`] reported
/// them; the best constant's NLL on the validation split (flat, dashed) and the
/// held-out split's NLLs, when known.
pub fn training_curve(
    architecture: &str,
    epochs: &[EpochReport],
    validation_constant_nll: Option<f64>,
    held_out: Option<HeldOutNll>,
) -> LinePlot {
    let x = |e: &EpochReport| e.epoch as f64;
    let (first, last) = (epochs.first().map_or(0.0, x), epochs.last().map_or(1.0, x));
    let flat = |y: f64| vec![(first, y), (last.max(first + 1.0), y)];
    let mut series = vec![
        Series {
            name: "training NLL (mean over the epoch)".into(),
            colour: TRAIN,
            points: epochs.iter().map(|e| (x(e), e.train_nll)).collect(),
            dashed: false,
        },
        Series {
            name: "validation NLL".into(),
            colour: VALIDATION,
            points: epochs
                .iter()
                .map(|e| (x(e), e.validation_nll.unwrap_or(f64::NAN)))
                .collect(),
            dashed: false,
        },
    ];
    if let Some(c) = validation_constant_nll {
        series.push(Series {
            name: format!("validation, best constant cost ({c:.2})"),
            colour: VALIDATION,
            points: flat(c),
            dashed: true,
        });
    }
    if let Some(h) = held_out {
        series.push(Series {
            name: format!("held-out NLL of the kept weights ({:.2})", h.learned),
            colour: HELD_OUT,
            points: flat(h.learned),
            dashed: false,
        });
        series.push(Series {
            name: format!("held-out, best constant cost ({:.2})", h.best_constant),
            colour: HELD_OUT,
            points: flat(h.best_constant),
            dashed: true,
        });
        if let Some(handcrafted) = h.handcrafted {
            series.push(Series {
                name: format!("held-out, handcrafted map ({handcrafted:.2})"),
                colour: HANDCRAFTED,
                points: flat(handcrafted),
                dashed: true,
            });
        }
    }
    LinePlot {
        title: format!("{architecture}: NLL per demonstration"),
        x_label: "epoch".into(),
        y_label: "NLL (nats)".into(),
        series,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn epoch(epoch: usize, train_nll: f64, validation_nll: Option<f64>) -> EpochReport {
        EpochReport {
            epoch,
            steps: epoch as u64 * 10,
            loss: train_nll,
            train_nll,
            ranking: None,
            validation_nll,
            validation_ranking: None,
            best_epoch: Some(epoch),
            learning_rate: 0.003,
            samples_per_s: 10.0,
        }
    }

    #[test]
    fn the_curve_has_a_point_per_epoch_and_the_references_flat() {
        let epochs = [
            epoch(1, 40.0, Some(39.0)),
            epoch(2, 38.0, None),
            epoch(3, 36.0, Some(37.5)),
        ];
        let held_out = HeldOutNll {
            learned: 36.8,
            best_constant: 41.0,
            handcrafted: Some(39.4),
        };
        let plot = training_curve("fcn", &epochs, Some(41.0), Some(held_out));
        assert_eq!(plot.series.len(), 6);
        assert_eq!(plot.series[5].points, vec![(1.0, 39.4), (3.0, 39.4)]);
        assert_eq!(
            plot.series[0].points,
            vec![(1.0, 40.0), (2.0, 38.0), (3.0, 36.0)]
        );
        assert!(
            plot.series[1].points[1].1.is_nan(),
            "no validation in epoch 2: a gap"
        );
        assert_eq!(plot.series[2].points, vec![(1.0, 41.0), (3.0, 41.0)]);
        assert!(plot.series[2].dashed && plot.series[4].dashed);
        let image = plot.render(720, 440);
        assert_eq!((image.width, image.height), (720, 440));
        // A run without epochs (resumed at its end, say) still draws.
        training_curve("fcn", &[], None, None).render(720, 440);
    }
}
