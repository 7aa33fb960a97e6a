//! The default viewer layout: the 3D scene and the events on the left; per cylinder a tab of
//! plots (position, error, valve command, pressures); one tab of the CAN figures.
//!
//! The time panel starts on the simulated-time timeline, following the newest data: a live
//! run (`--rerun spawn|connect`) is watched as it happens, and a saved recording opens on
//! its last tick, the whole run in the plots, to be scrubbed back from there. The time panel
//! starts collapsed to its one-line timeline, the blueprint and selection panels closed, so
//! the views get the window (one click opens each).

use rerun::blueprint::components::{PanelState, PlayState};
use rerun::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial3DView, Tabs,
    TextLogView, TimePanel, TimeSeriesView, Vertical,
};

use crate::{Layout, TIMELINE, paths};

/// The layout for a run with `layout`'s columns.
pub(crate) fn default_blueprint(layout: &Layout) -> Blueprint {
    let cylinders = layout
        .columns
        .iter()
        .filter_map(|c| c.strip_suffix("_ref_m"));
    let mut tabs: Vec<ContainerLike> = cylinders
        .map(|c| {
            let plot = |name: &str, leaf: &str| -> ContainerLike {
                TimeSeriesView::new(format!("{c} {name}"))
                    .with_origin(paths::cylinder(c, leaf))
                    .into()
            };
            Vertical::new([
                plot("position", "position"),
                plot("error", "error"),
                plot("valve command", "valve_command"),
                plot("pressure", "pressure"),
            ])
            .with_name(c)
            .into()
        })
        .collect();
    tabs.push(
        Vertical::new([
            TimeSeriesView::new("controller latency")
                .with_origin(paths::CAN_LATENCY)
                .into(),
            TimeSeriesView::new("deadline misses")
                .with_origin(paths::CAN_DEADLINE_MISSES)
                .into(),
            TimeSeriesView::new("bus load")
                .with_origin(paths::CAN_BUS_LOAD)
                .into(),
            TimeSeriesView::new("safe state")
                .with_origin(paths::SAFE_STATE)
                .into(),
        ])
        .with_name("CAN")
        .into(),
    );
    Blueprint::new(Horizontal::new([
        Vertical::new([
            Spatial3DView::new("scene").with_origin(paths::SCENE).into(),
            TextLogView::new("events").with_origin("/events").into(),
        ])
        .with_row_shares([3.0, 1.0])
        .into(),
        Tabs::new(tabs).into(),
    ]))
    .with_time_panel(
        TimePanel::new()
            .with_state(PanelState::Collapsed)
            .with_timeline(TIMELINE)
            .with_play_state(PlayState::Following),
    )
    .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
    .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
}
