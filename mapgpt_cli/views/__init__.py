"""Views: the 36 discretised views of a viewpoint rendered from its Matterport3D skybox, as the
simulator renders them (render), from the download's inputs (skybox), for the views an agent
can be shown (select), as a resumable batch into an `--images` folder (job, writer)."""

from mapgpt_cli.views.job import RenderPlan, default_jobs, plan_render, run_render
from mapgpt_cli.views.render import Camera, camera_axes, render_discretized, render_view, view_angles
from mapgpt_cli.views.select import VIEW_MODES, ViewpointViews, needed_views, resolve_scans, select_views
from mapgpt_cli.views.skybox import SkyboxSource, demo_skybox_dir, find_source, load_strip
from mapgpt_cli.views.writer import FORMATS, SETTINGS_FILE, ViewSettings, prepare_out_dir, view_path

__all__ = [
    "FORMATS",
    "SETTINGS_FILE",
    "VIEW_MODES",
    "Camera",
    "RenderPlan",
    "SkyboxSource",
    "ViewSettings",
    "ViewpointViews",
    "camera_axes",
    "default_jobs",
    "demo_skybox_dir",
    "find_source",
    "load_strip",
    "needed_views",
    "plan_render",
    "prepare_out_dir",
    "render_discretized",
    "render_view",
    "resolve_scans",
    "run_render",
    "select_views",
    "view_angles",
    "view_path",
]
