"""SAPIEN's default camera shader without the pictures that nothing here reads.

The default shader makes 18 pictures a frame; the camera reads three (Color, Position,
Segmentation). On a CPU renderer (lavapipe) every picture costs memory traffic for each pixel, so
the camera renders with a copy of the default shader whose composite pass writes only Color and
Position, whose G-buffer drops the unused Custom target, and which has no line and point passes
(nothing here draws lines or points): about a quarter less render time, and the three pictures are
bit-identical to the default shader's (tested). The copy is made from the installed SAPIEN's own
files; if an edit does not find the text it expects (another SAPIEN version), the camera keeps the
default shader and says so once.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import warnings
from functools import cache
from pathlib import Path

import sapien

from pack_sim.assets.item_library import default_asset_dir

UNUSED_PASSES = ("line.frag", "line.vert", "point.frag", "point.vert")

EDITS: tuple[tuple[str, str, str], ...] = (
    (
        "composite0.frag",
        "layout(set = 0, binding = 3) uniform sampler2D samplerLineDepth;\n"
        "layout(set = 0, binding = 4) uniform sampler2D samplerLine;\n"
        "layout(set = 0, binding = 5) uniform sampler2D samplerPointDepth;\n"
        "layout(set = 0, binding = 6) uniform sampler2D samplerPoint;\n"
        "layout(set = 0, binding = 7) uniform sampler2D samplerGbufferDepth;\n",
        "layout(set = 0, binding = 3) uniform sampler2D samplerGbufferDepth;\n",
    ),
    (
        "composite0.frag",
        "layout(location = 1) out vec4 outDepthLinear;\n"
        "layout(location = 2) out vec4 outSegmentationView0;\n"
        "layout(location = 3) out vec4 outSegmentationView1;\n"
        "layout(location = 4) out vec4 outPosition;\n",
        "layout(location = 1) out vec4 outPosition;\n",
    ),
    ("composite0.frag", "  outDepthLinear.x = position.z;\n", ""),
    (
        "composite0.frag",
        "  uvec2 seg = texture(samplerSegmentation, inUV).xy;\n"
        "  outSegmentationView0 = mix(vec4(0,0,0,1), colors[seg.x % 60], sign(seg.x));\n"
        "  outSegmentationView1 = mix(vec4(0,0,0,1), colors[seg.y % 60], sign(seg.y));\n",
        "",
    ),
    (
        "composite0.frag",
        "  vec4 lineColor = texture(samplerLine, inUV);\n"
        "  if (texture(samplerLineDepth, inUV).x < 1) {\n"
        "    outColor = vec4(lineColor.xyz, 1);\n"
        "  }\n"
        "\n"
        "  vec4 pointColor = texture(samplerPoint, inUV);\n"
        "  if (texture(samplerPointDepth, inUV).x < 1) {\n"
        "    outColor = vec4(pointColor.xyz, 1);\n"
        "  }\n",
        "",
    ),
    (
        "gbuffer.frag",
        "layout(location = 5) out vec4 outCustom;\nlayout(location = 6) out vec4 outEmission;\n",
        "layout(location = 5) out vec4 outEmission;\n",
    ),
    ("gbuffer.frag", "  outCustom = vec4(objectCoord, 1);\n", ""),
    ("deferred.frag", "layout(set = 2, binding = 6) uniform sampler2D samplerCustom;\n", ""),
)


def _edited(source: Path) -> dict[str, str] | None:
    """The edited files' texts, or None when an edit does not match exactly once."""
    texts: dict[str, str] = {}
    for name, old, new in EDITS:
        text = texts.get(name)
        if text is None:
            path = source / name
            if not path.is_file():
                return None
            text = path.read_text()
        if text.count(old) != 1:
            return None
        texts[name] = text.replace(old, new)
    return texts


@cache
def camera_shader_dir() -> str:
    """The trimmed copy of the installed default camera shader (made once per machine, in the
    asset cache), or SAPIEN's default shader folder when the edits do not apply."""
    default = Path(sapien.render.get_camera_shader_dir())
    texts = _edited(default)
    if texts is None:
        warnings.warn(
            f"{default}: not the SAPIEN camera shader pack_sim knows; rendering with it unchanged",
            stacklevel=2,
        )
        return str(default)
    h = hashlib.sha256(sapien.__version__.encode())
    for path in sorted(default.parent.rglob("*")):
        if path.is_file() and path.parent.name in (default.name, "common"):
            h.update(path.name.encode() + path.read_bytes())
    h.update(repr(EDITS).encode())
    root = default_asset_dir() / f"camera_shader-{h.hexdigest()[:12]}"
    target = root / "camera"
    if not (root / "done").exists():
        root.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".camera_shader-", dir=root.parent))
        try:
            shutil.copytree(default.parent / "common", tmp / "common")  # included as ../common
            shutil.copytree(default, tmp / "camera", ignore=shutil.ignore_patterns(*UNUSED_PASSES))
            for name, text in texts.items():
                (tmp / "camera" / name).write_text(text)
            (tmp / "done").write_text("trimmed SAPIEN default camera shader\n")
            os.chmod(tmp, 0o755)
            try:
                os.rename(tmp, root)
            except OSError:  # another process finished first: its copy is the same
                shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return str(target)


def add_camera(
    scene: sapien.Scene, name: str, width: int, height: int, near: float, far: float
) -> sapien.render.RenderCameraComponent:
    """A camera that renders with the trimmed shader (the process-wide default is left as it was)."""
    previous = sapien.render.get_camera_shader_dir()
    sapien.render.set_camera_shader_dir(camera_shader_dir())
    try:
        return scene.add_camera(name, width, height, 1.0, near, far)
    finally:
        sapien.render.set_camera_shader_dir(previous)
