//! The scales of the figures: the heat map's one colour range for all panels, its captions for
//! a finite and an infinite null cost, and the study bands of bounded metrics clipped to the
//! range the metric can take.

use std::path::Path;

use ceslam::plot::ce::{sector_caption, shared_range};
use ceslam::plot::study::{clip_to, metric_bounds};
use ceslam::study::StoreData;

#[test]
fn the_heat_maps_colour_range_spans_every_sectors_finite_costs() {
    // Two sectors' costs and null costs, with infeasible candidates and an infeasible null.
    let sector_a = [-1320.0, -900.0, f64::INFINITY, -127.0];
    let sector_b = [-1480.0, -40.0, f64::INFINITY, f64::INFINITY];
    let all = sector_a.iter().chain(&sector_b).copied();
    assert_eq!(shared_range(all), (-1480.0, -40.0));
    // One sector alone would have had its own scale; the shared one holds both.
    assert_eq!(shared_range(sector_a), (-1320.0, -127.0));
    assert_eq!(shared_range([5.0, 5.0, f64::INFINITY]), (4.5, 5.5));
    assert_eq!(shared_range([f64::INFINITY, f64::NAN]), (0.0, 1.0));
    assert_eq!(sector_caption(6, -127.0), "sector 6: null cost -127");
    assert_eq!(
        sector_caption(9, f64::INFINITY),
        "sector 9: null cost ∞ (null profile infeasible)"
    );
}

#[test]
fn bands_of_bounded_metrics_are_clipped_to_their_range() {
    let store = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/studies/robust-tcm-arms");
    let data = StoreData::read(&store).unwrap();
    // Six sectors are planned in every run: an interval reaching 6.13 stops at 6.
    let sectors = metric_bounds(&data, "sectors_applied");
    assert_eq!(sectors, (Some(0.0), Some(6.0)));
    assert_eq!(clip_to(6.13, sectors), 6.0);
    assert_eq!(clip_to(5.2, sectors), 5.2);
    // An RMSE cannot be negative.
    let rmse = metric_bounds(&data, "rmse_controlled");
    assert_eq!(rmse, (Some(0.0), None));
    assert_eq!(clip_to(-0.004, rmse), 0.0);
    assert_eq!(clip_to(0.03, rmse), 0.03);
    // At most every landmark is mapped (30 by default); a cost has no bound.
    assert_eq!(
        metric_bounds(&data, "mapped_controlled"),
        (Some(0.0), Some(30.0))
    );
    assert_eq!(
        clip_to(30.4, metric_bounds(&data, "mapped_controlled")),
        30.0
    );
    assert_eq!(
        metric_bounds(&data, "realised_minus_predicted"),
        (None, None)
    );
}
