"""Writes foxglove/colonav.json, the Foxglove layout for colonav's run logs
(`runs/<name>/run.mcap`), with Foxglove's own layout API (PyPI `foxglove-sdk`,
module `foxglove.layouts`):

    python3 -m venv /tmp/fx && /tmp/fx/bin/pip install "foxglove-sdk==0.30.*"
    /tmp/fx/bin/python foxglove/make_layout.py

Panels: the tip camera's RGB frame with the navigation target, its depth
(turbo colour map, 0-150 mm), a 3D view of the colon (centerline and wall
rings from /colon/scene) with the tip pose and the body, and plots of the
training metrics (/metrics/update) and of each episode (/metrics/episode).
The topics are those of actors/src/runtime/mcap_log.rs (CHANNELS); a test
there checks that every topic and field named here exists.
"""
import json
import os

import foxglove.layouts as fl


def plot(title, series):
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(paths=[fl.PlotSeries(value=v, label=label, timestamp_method="receiveTime") for label, v in series]),
    )


def layout():
    rgb = fl.ImagePanel(
        title="RGB + target",
        config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(
                image_topic="/camera/rgb",
                annotations={"/camera/target": fl.ImageAnnotationSettings(visible=True)},
            )
        ),
    )
    depth = fl.ImagePanel(
        title="depth (mm)",
        config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(
                image_topic="/camera/depth",
                color_mode="colormap",
                color_map="turbo",
                min_value=0.0,
                max_value=150.0,
                annotations={"/camera/target": fl.ImageAnnotationSettings(visible=True)},
            )
        ),
    )
    scene = fl.ThreeDeePanel(
        title="colon, tip and body (m)",
        config=fl.ThreeDeeConfig(
            follow_tf="colon",
            camera_state=fl.ThreeDeeCameraState(distance=1.5, perspective=True, phi=50.0, theta_offset=45.0),
            topics={
                "/colon/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                "/robot/tip": fl.BaseRendererPoseTopicSettings(visible=True, type="axis", axis_scale=0.03),
                "/robot/body": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.004),
            },
        ),
    )
    learning = plot(
        "learning (window of the last 100 episodes)",
        [
            ("success rate", "/metrics/update.it.window.success_rate"),
            ("progress", "/metrics/update.it.window.mean_progress"),
        ],
    )
    returns = plot("mean return", [("return", "/metrics/update.it.window.mean_return")])
    episodes = plot(
        "episodes",
        [
            ("S_nav", "/metrics/episode.metrics.s_nav"),
            ("D_geo", "/metrics/episode.metrics.d_geo"),
            ("progress", "/metrics/episode.progress"),
        ],
    )
    ppo = plot("PPO", [("KL", "/metrics/update.it.update.kl"), ("clip fraction", "/metrics/update.it.update.clip_frac")])
    column = lambda *panels: fl.SplitContainer(direction="column", items=[fl.SplitItem(content=p) for p in panels])
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=1, content=column(rgb, depth)),
                fl.SplitItem(proportion=2, content=scene),
                fl.SplitItem(proportion=1, content=column(learning, returns, episodes, ppo)),
            ],
        )
    )


if __name__ == "__main__":
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "colonav.json")
    text = json.dumps(json.loads(layout().to_json()), indent=2) + "\n"
    with open(out, "w") as f:
        f.write(text)
    print("wrote", out)
