"""Views: the 36 discretised views of a viewpoint rendered from its Matterport3D skybox as the
simulator renders them (render), from the download's inputs (skybox), for the views an agent can
be shown (select), as a resumable batch into an `--images` folder (job, writer), and their
captions through a vision model (caption, caption_run). Names load on first use: importing the
package pulls in neither numba nor OpenCV.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mapgpt_cli._lazy import lazy_exports

if TYPE_CHECKING:
    from mapgpt_cli.views.caption import CaptionJob as CaptionJob
    from mapgpt_cli.views.caption import caption_request as caption_request
    from mapgpt_cli.views.caption import parse_caption_reply as parse_caption_reply
    from mapgpt_cli.views.caption_run import CaptionOptions as CaptionOptions
    from mapgpt_cli.views.caption_run import plan_captions as plan_captions
    from mapgpt_cli.views.caption_run import run_captions as run_captions
    from mapgpt_cli.views.job import RenderPlan as RenderPlan
    from mapgpt_cli.views.job import default_jobs as default_jobs
    from mapgpt_cli.views.job import plan_render as plan_render
    from mapgpt_cli.views.job import run_render as run_render
    from mapgpt_cli.views.render import Camera as Camera
    from mapgpt_cli.views.render import camera_axes as camera_axes
    from mapgpt_cli.views.render import render_discretized as render_discretized
    from mapgpt_cli.views.render import render_view as render_view
    from mapgpt_cli.views.render import view_angles as view_angles
    from mapgpt_cli.views.select import VIEW_MODES as VIEW_MODES
    from mapgpt_cli.views.select import ViewpointViews as ViewpointViews
    from mapgpt_cli.views.select import needed_views as needed_views
    from mapgpt_cli.views.select import resolve_scans as resolve_scans
    from mapgpt_cli.views.select import select_views as select_views
    from mapgpt_cli.views.skybox import SkyboxSource as SkyboxSource
    from mapgpt_cli.views.skybox import demo_skybox_dir as demo_skybox_dir
    from mapgpt_cli.views.skybox import find_source as find_source
    from mapgpt_cli.views.skybox import load_strip as load_strip
    from mapgpt_cli.views.writer import FORMATS as FORMATS
    from mapgpt_cli.views.writer import SETTINGS_FILE as SETTINGS_FILE
    from mapgpt_cli.views.writer import ViewSettings as ViewSettings
    from mapgpt_cli.views.writer import prepare_out_dir as prepare_out_dir
    from mapgpt_cli.views.writer import view_path as view_path

_EXPORTS = {
    "RenderPlan": "mapgpt_cli.views.job",
    "default_jobs": "mapgpt_cli.views.job",
    "plan_render": "mapgpt_cli.views.job",
    "run_render": "mapgpt_cli.views.job",
    "Camera": "mapgpt_cli.views.render",
    "camera_axes": "mapgpt_cli.views.render",
    "render_discretized": "mapgpt_cli.views.render",
    "render_view": "mapgpt_cli.views.render",
    "view_angles": "mapgpt_cli.views.render",
    "VIEW_MODES": "mapgpt_cli.views.select",
    "ViewpointViews": "mapgpt_cli.views.select",
    "needed_views": "mapgpt_cli.views.select",
    "resolve_scans": "mapgpt_cli.views.select",
    "select_views": "mapgpt_cli.views.select",
    "SkyboxSource": "mapgpt_cli.views.skybox",
    "demo_skybox_dir": "mapgpt_cli.views.skybox",
    "find_source": "mapgpt_cli.views.skybox",
    "load_strip": "mapgpt_cli.views.skybox",
    "FORMATS": "mapgpt_cli.views.writer",
    "SETTINGS_FILE": "mapgpt_cli.views.writer",
    "ViewSettings": "mapgpt_cli.views.writer",
    "prepare_out_dir": "mapgpt_cli.views.writer",
    "view_path": "mapgpt_cli.views.writer",
    "CaptionJob": "mapgpt_cli.views.caption",
    "caption_request": "mapgpt_cli.views.caption",
    "parse_caption_reply": "mapgpt_cli.views.caption",
    "CaptionOptions": "mapgpt_cli.views.caption_run",
    "plan_captions": "mapgpt_cli.views.caption_run",
    "run_captions": "mapgpt_cli.views.caption_run",
}

__all__ = [
    "Camera",
    "CaptionJob",
    "CaptionOptions",
    "FORMATS",
    "RenderPlan",
    "SETTINGS_FILE",
    "SkyboxSource",
    "VIEW_MODES",
    "ViewSettings",
    "ViewpointViews",
    "camera_axes",
    "caption_request",
    "default_jobs",
    "demo_skybox_dir",
    "find_source",
    "load_strip",
    "needed_views",
    "parse_caption_reply",
    "plan_captions",
    "plan_render",
    "prepare_out_dir",
    "render_discretized",
    "render_view",
    "resolve_scans",
    "run_captions",
    "run_render",
    "select_views",
    "view_angles",
    "view_path",
]
__getattr__ = lazy_exports(__name__, _EXPORTS)
