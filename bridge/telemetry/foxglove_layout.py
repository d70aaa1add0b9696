"""The Foxglove layout of a flight: 3-D scene, plots of the regulated variables and the inputs, map, log.

    tiltrotor foxglove --layout docs/foxglove/layout.json --vehicle provant2_load

`layout(vehicle)` builds it with foxglove-sdk's layout types (`foxglove.layouts`), so every panel and
field is one the SDK knows; the topics are the table's keys of `vehicle` (the MCAP topics and
the live channels alike: `fly` names the vehicle after its vehicle file, `provant2_load`, and SITL
`sitl<I>`). Panels:

- 3-D (frame `world`, following `uav`): scene/vehicle (aircraft, rope, load), scene/world
  (obstacles, safe zones, reference path), scene/controller (predicted path, tube, goal), tf;
- plots: x, y, z of the load and of B with the reference, psi; the applied inputs f_R, f_L and
  tau_alpha_R, tau_alpha_L; the rope tension;
- map: location/uav and location/load (foxglove.LocationFix) over geo/world (foxglove.GeoJSON);
- log: status (foxglove.Log).

Message paths quote the topic ("tiltrotor/v/state/load".q.x_L): the keys have no leading slash.
"""

from __future__ import annotations

import json

from bridge.telemetry.topics import topic


def _path(name: str, vehicle: str, field: str) -> str:
    return f'"{topic(name).key_for(vehicle)}".{field}'


def layout(vehicle: str = "provant2_load"):
    """The layout (a `foxglove.layouts.Layout`) for the topics of `vehicle`."""
    import foxglove.layouts as fl

    key = lambda name: topic(name).key_for(vehicle)  # noqa: E731

    def series(name: str, field: str, label: str, **style) -> fl.PlotSeries:
        return fl.PlotSeries(value=_path(name, vehicle, field), label=label, timestamp_method="receiveTime", **style)

    def plot(title: str, paths: list) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=paths, show_legend=True, legend_display="top"))

    scene = fl.ThreeDeePanel(
        title="3-D: aircraft, rope, load, obstacles, prediction, tube, goal",
        config=fl.ThreeDeeConfig(
            follow_tf="uav",
            topics={
                key("scene_vehicle"): fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                key("scene_world"): fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                key("scene_controller"): fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            },
        ),
    )
    position = plot(
        "position of the load and of B [m] with the reference",
        [
            series("state_load", "q.x_L", "x_L"),
            series("state_load", "q.y_L", "y_L"),
            series("state_load", "q.z_L", "z_L"),
            series("reference", "position[0]", "x_ref", line_style="dashed"),
            series("reference", "position[1]", "y_ref", line_style="dashed"),
            series("reference", "position[2]", "z_ref", line_style="dashed"),
            series("state_uav", "q.z", "z of B", line_style="dotted"),
        ],
    )
    yaw = plot(
        "yaw [rad] and rope tension [N]",
        [
            series("state_load", "q.psi_L", "psi_L"),
            series("state_uav", "q.psi", "psi of B"),
            series("reference", "psi", "psi_ref", line_style="dashed"),
            series("state_uav", "rope_tension", "rope tension T"),
        ],
    )
    thrusts = plot(
        "thrusts f_R, f_L [N]",
        [series("setpoint", "applied.f_R", "f_R"), series("setpoint", "applied.f_L", "f_L")],
    )
    torques = plot(
        "servo torques tau_alpha_R, tau_alpha_L [N m]",
        [
            series("setpoint", "applied.tau_alpha_R", "tau_alpha_R"),
            series("setpoint", "applied.tau_alpha_L", "tau_alpha_L"),
        ],
    )
    world_map = fl.MapPanel(
        title="map: B, the load, obstacles and geofences",
        config=fl.MapConfig(
            layer="map",
            follow_topic=key("location_uav"),
            zoom_level=20,
            topic_colors={key("location_uav"): "#3333e6", key("location_load"): "#8c5749", key("geo_world"): "#1f78b4"},
        ),
    )
    log = fl.LogPanel(title="status", config=fl.LogConfig(topic_to_render=key("status"), min_log_level=1))
    plots = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(content=position),
            fl.SplitItem(content=yaw),
            fl.SplitItem(content=thrusts),
            fl.SplitItem(content=torques),
        ],
    )
    right = fl.SplitContainer(
        direction="column", items=[fl.SplitItem(proportion=2, content=world_map), fl.SplitItem(content=log)]
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=2, content=scene),
                fl.SplitItem(proportion=2, content=plots),
                fl.SplitItem(proportion=1, content=right),
            ],
        )
    )


def layout_json(vehicle: str = "provant2_load") -> str:
    """The layout as indented JSON text."""
    return json.dumps(json.loads(layout(vehicle).to_json()), indent=2) + "\n"
