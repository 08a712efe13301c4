"""The Foxglove layout of docs/foxglove-layout.json, built with the SDK's own layout types.

``python -m shared.foxglove_layout > docs/foxglove-layout.json`` writes it; a test checks
that the file in docs/ is what this module builds and that it names only topics the
view and the recordings have (shared/foxglove_convert.py). Panels:

* 3D: the world, the objects and movers, the robot (frames and capsules), the scan,
  the true and estimated poses with the covariance ellipse, the plan's targets and
  route; the camera follows the ``base`` frame;
* Image: the wrist camera with the detected marker drawn on it;
* Plot "top level": w, α of Mobile, Acquisition, Retract (the paper's Fig. 6);
* Plot "platform and tool": the target/obstacle weights of both lower levels;
* Raw messages: the mission state (phase, task, stop and its reason).
"""

from __future__ import annotations

import json

import foxglove.layouts as fl

BEHAVIOURS = ("mobile", "acquisition", "retract")


def _plot(title: str, paths: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=p, label=label, enabled=True, timestamp_method="receiveTime") for p, label in paths],
        show_legend=True, legend_display="top", min_y_value=-1.05, max_y_value=1.05, x_axis_val="timestamp",
    ))


def build_layout() -> fl.Layout:
    scene = {t: fl.BaseRendererSceneUpdateTopicSettings(visible=True)
             for t in ("/world", "/world/objects", "/robot", "/pose/covariance", "/plan/targets", "/plan/route")}
    topics: dict = {
        **scene,
        "/scan": fl.BaseRendererLaserScanTopicSettings(visible=True, point_size=4.0, color_mode="flat", flat_color="#ff3030"),
        "/pose/estimated": fl.BaseRendererPoseTopicSettings(visible=True),
        "/pose/true": fl.BaseRendererPoseTopicSettings(visible=True),
    }
    three_d = fl.ThreeDeePanel(title="world and robot", config=fl.ThreeDeeConfig(
        follow_tf="base", follow_mode="follow-position", topics=topics,
        camera_state=fl.ThreeDeeCameraState(distance=9.0, perspective=True, phi=50.0, theta_offset=-90.0),
    ))
    image = fl.ImagePanel(title="wrist camera", config=fl.ImageConfig(image_mode=fl.ImageModeConfig(
        image_topic="/camera/image", calibration_topic="/camera/calibration",
        annotations={"/camera/annotations": fl.ImageAnnotationSettings(visible=True)},
    )))
    top = _plot("top level (Fig. 6): w and alpha",
                [(f"/weights/top.w.{b}", f"w {b}") for b in BEHAVIOURS]
                + [(f"/weights/top.alpha.{b}", f"alpha {b}") for b in BEHAVIOURS])
    lower = _plot("platform and tool: w target / obstacle",
                  [("/weights/platform.w.target", "platform w target"), ("/weights/platform.w.obstacle", "platform w obstacle"),
                   ("/weights/tool.w.target", "tool w target"), ("/weights/tool.w.obstacle", "tool w obstacle")])
    mission = fl.RawMessagesPanel(title="mission", config=fl.RawMessagesConfig(topic_path="/mission", expansion="all"))
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=3, content=three_d),
            fl.SplitItem(proportion=2, content=top),
        ])),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=2, content=image),
            fl.SplitItem(proportion=2, content=lower),
            fl.SplitItem(proportion=1, content=mission),
        ])),
    ]))


def layout_json() -> str:
    """The layout as the indented JSON text of docs/foxglove-layout.json."""
    return json.dumps(json.loads(build_layout().to_json()), indent=2) + "\n"


if __name__ == "__main__":
    print(layout_json(), end="")
