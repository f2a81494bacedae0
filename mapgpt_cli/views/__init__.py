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

__getattr__ = lazy_exports(__name__)
