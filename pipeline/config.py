"""Typed, validated shot configuration: one TOML file describes one shot.

`load_shot(path)` parses and validates everything once, before anything runs or is written, and
raises `ShotError` with a one-line message naming the file, the key and the reason. Every field
has a unit and a default; the resolved shot (all defaults filled in) is what the stages see.
"""

from __future__ import annotations

import datetime
import difflib
import hashlib
import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
import tomli_w
import tomllib
from pydantic import BaseModel, Discriminator, Field, Tag, ValidationError, model_validator

from .errors import InputError
from .geometry import CAMERA_FAR, CAMERA_NEAR
from .io.images import ImageError, read_image
from .sections import (
    MODEL_DOC,
    NAME_MAX,
    RadiusRange,
    UnitInterval,
    Vec3,
    _check_range,
    _Section,
)
from .sim.models import CONFIGS, DEFAULT_MODEL
from .surfaces import DEFAULT_SHAPE, KINDS, shape_owners, surface_kind
from .texels import longer_side_shape

PROCEDURAL_TEXTURES = ("brick_wall", "plaster", "stone", "patterned_glass")
"""Built-ins with their own colour and height (pipeline/sim/textures.py), seeded from shot.seed."""
BUILTIN_TEXTURES = (*PROCEDURAL_TEXTURES, "brick", "gravel", "grass", "flat", "sine")
DEFAULT_TEXTURE = "brick_wall"
# The PBR texture set of [surface] (image paths relative to the shot file).
PBR_KEYS = ("base_color", "height_map", "normal_map", "roughness_map")

ORTHOGONAL_MAX_SPP = 4 * 2**15
SamplerName = Literal["independent", "stratified", "multijitter", "orthogonal", "ldsampler"]
"""Mitsuba's samplers a shot may choose (render.sampler; their pass rules: render/samplers.py)."""

# Bumped whenever the simulation's numerics change, so stale simulation output is recomputed.
# 2: the numba kernels in IEEE arithmetic (no fused multiply-adds); 3: the frame table's normal and
# fate, drops that let go (detachment; on a plane up to 90 degrees every other column is unchanged).
SIMULATION_VERSION = 3
# Bumped whenever the simulation's numerics change on the charts it is hashed for (every curved
# chart; before 4 only those not developable and meshes) and nowhere else, so the plane's keys stay.
# 1: the pinning field drawn over the surface's points, the contact line and the footprint read in
# true metres; v wrapping on a mesh. 2: a step's J^-1 from two independent reciprocals (its rounding, not
# its value: the same inverse of the same bilinear metric). 3: a mesh's chart field sized to its
# faces, where it ends read from an outline of its own. 4: the paper's model reads its chart lookups at
# x / W as x * (1 / W) (rounding only), on the cylinder too: since then hashed on every curved chart.
CURVED_CHART_VERSION = 4
# Bumped whenever the render's output for the same settings changes, so old frames are redone.
# 2: box film filter, frames rendered in deterministic passes; 3: light sampling weights; 4: the wet
# material mixed by W per lookup (wetmix), drop meshes cut to the frame's drops, the wet pane (wetglass).
# 5: the studio's shadow rays all go to the window, its sky left to BSDF sampling (render/lights.py).
# 6: a surface rough everywhere samples its broad specular lobe less (scene.main_specular_sampling_rate).
RENDER_VERSION = 6
# render.split's own version: its frames render again when its sampling changes, the others keep their key.
# 3: the reflected branch traced in the same path loop as the transmitted one, after it (its samples).
# 4: through a pane, a camera path splits again at its second drop or pane interface
# (integrators.SPLIT_DEPTH_THROUGH_GLASS).
SPLIT_VERSION = 4


class ShotError(InputError):
    """A shot file that cannot be used; the message is one line: file, key, reason."""


class ShotSection(_Section):
    name: str = Field("shot", min_length=1, max_length=NAME_MAX, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
    """Shot name: names the output folder and the frames (letters, digits, `_ . -`, starting with a
    letter or digit, at most 100 characters)."""
    frames: int = Field(48, ge=1, le=100_000)
    """Number of frames to simulate and render."""
    fps: float = Field(24.0, ge=1, le=1000)
    """Frames per second (frame f shows time (f - 1) / fps)."""
    seed: int = Field(0, ge=0, lt=2**63)
    """Seed of every random choice (initial droplets); same seed, same output."""
    substeps: int = Field(10, ge=1, le=10_000)
    """Simulation substeps per frame; the physical step is dt = 1 / (fps * substeps) seconds."""


ShapeName = Literal[tuple(KINDS)]  # type: ignore[valid-type]


class SurfaceSection(_Section):
    shape: ShapeName = DEFAULT_SHAPE
    """The kind of surface (model.md 1): `plane` (a W x H rectangle), `cylinder` (`radius`, `length`),
    `sheet` (a W x H rectangle bent across its width to `bend_radius`: a windshield), `sphere`
    (`radius`), `mesh` (a triangle mesh file with UVs, `mesh`)."""
    radius: float | None = Field(None, ge=0.001, le=10)
    """cylinder, sphere: radius in metres (default 0.04 a cylinder, 0.05 a sphere)."""
    length: float | None = Field(None, ge=0.001, le=100)
    """cylinder: length along its axis in metres (default 0.3)."""
    bend_radius: float | None = Field(None, ge=0.01, le=1e5)
    """sheet: radius in metres the sheet is bent to across its width, convex on its normal side (a
    windshield's: sag over chord R (1 - cos(W / 2R)) / W ~ W / 8R, 1-3.5 %; default 10)."""
    mesh: str | None = None
    """mesh: the mesh file (OBJ, PLY, glTF/GLB with UVs) relative to the shot file, in metres; its
    UVs are the chart (docs/curved.md)."""
    texture: str = DEFAULT_TEXTURE
    """Built-in name (procedural: brick_wall, plaster, stone, patterned_glass; photos: brick, gravel,
    grass; flat, sine) or an image path relative to the shot file (a photo: luminance is height)."""
    size: tuple[Annotated[float, Field(ge=0.001, le=100)], Annotated[float, Field(ge=0.001, le=100)]] = (0.4, 0.4)
    """plane: [W, H] of the surface in metres (W across, H up the slope). Other shapes derive the
    size of their chart (a cylinder: 2 pi radius x length, a sphere: 2 pi radius x pi radius; a mesh:
    from its UVs, docs/curved.md)."""
    tilt: float = Field(90.0, ge=0, le=180)
    """Degrees from horizontal. A plane: 0 = floor, 90 = wall, 180 = ceiling (water hangs); a
    cylinder: its axis, 0 = lying like a rail, 90 = upright like a bottle; not a sphere's key; a mesh:
    not read (its file says how it lies; only the default is taken)."""
    bump_height: float = Field(0.002, ge=0, le=0.1)
    """Height of the bumps in metres per unit of luminance."""
    blur: float = Field(0.0, ge=0, le=64)
    """Gaussian blur of the height field, sigma in texels (0 = none)."""
    sine_period: float = Field(0.02, ge=1e-4, le=100)
    """Period in metres of the ridges of the built-in `sine` texture."""
    resolution: int = Field(512, ge=8, le=8192)
    """Texels on the longer side of the built-in procedural, `flat` and `sine` textures."""
    invert_height: bool = False
    """Flip the luminance-as-height of a photo (texture path, photo built-in or base_color alone)."""
    base_color: str | None = None
    """PBR set: colour image (sRGB unless EXR); replaces `texture`."""
    height_map: str | None = None
    """PBR set: grey height image, h = bump_height * (grey - mean); needs base_color."""
    normal_map: str | None = None
    """PBR set: tangent-space RGB normal image (not with height_map); needs base_color."""
    normal_convention: Literal["opengl", "directx"] = "opengl"
    """Green axis of normal_map: `opengl` (+y up the image) or `directx` (green flipped)."""
    roughness_map: str | None = None
    """PBR set: grey roughness image (alpha); replaces trail.dry_roughness; needs base_color."""
    material: Literal["opaque", "pane"] = "opaque"
    """Render: `opaque` (the textured principled surface) or `pane`, a thin glass sheet seen through
    (thin dielectric, patterned by the normal map; the wet trail is a water film on it, `trail.pane_film`;
    see [background])."""
    pane_ior: float = Field(1.5, ge=1.0, le=3.0)
    """Render, pane: index of refraction of the glass (sets its reflectance; window glass 1.5)."""

    @model_validator(mode="before")
    @classmethod
    def _shape_keys(cls, data: Any) -> Any:
        """A key of one shape is refused under another, naming the shapes that read it; a shape
        with a chart of its own gets `size` from its keys."""
        if not isinstance(data, dict):
            return data
        shape = data.get("shape", DEFAULT_SHAPE)
        if shape not in KINDS:
            return data  # the literal names the bad shape
        for key in data:
            owners = shape_owners(key)
            if owners and shape not in owners:
                them = ", ".join(f'"{o}"' for o in owners)
                raise ValueError(f'{key}: read only by shape{"s" if len(owners) > 1 else ""} {them}, not "{shape}"')
        kind = KINDS[shape]
        for key in kind.UNREAD:
            if key in data:
                raise ValueError(f'{key}: a "{shape}" does not read it (it looks the same whichever way it turns)')
        data = {**kind.DEFAULTS, **data}
        size = kind.chart_size(data)
        return data if size is None else {**data, "size": tuple(float(x) for x in size)}

    @model_validator(mode="after")
    def _texture_set(self) -> SurfaceSection:
        kind = KINDS[self.shape]
        if self.tilt > kind.TILT_MAX:
            raise ValueError(f"tilt: {self.tilt:g} degrees is above the {kind.TILT_MAX:g} a {self.shape} takes")
        if self.bend_radius is not None and self.size[0] / self.bend_radius > math.pi / 2:
            raise ValueError(
                f"bend_radius: {self.bend_radius:g} m bends the {self.size[0]:g} m width by "
                f"{math.degrees(self.size[0] / self.bend_radius):.0f} degrees, more than the 90 a sheet takes"
            )
        if self.normal_map and self.height_map:
            raise ValueError("normal_map: cannot be combined with height_map (give one of them)")
        for key in PBR_KEYS[1:]:
            if getattr(self, key) and not self.base_color:
                raise ValueError(f"{key}: needs base_color (the colour image of the texture set)")
        if self.base_color and self.texture != DEFAULT_TEXTURE:
            raise ValueError(
                f"texture: {self.texture!r} cannot be combined with base_color (a PBR set replaces the texture)"
            )
        if self.invert_height and (self.height_map or self.normal_map):
            raise ValueError("invert_height: applies to luminance-as-height only, not with height_map/normal_map")
        if self.invert_height and not self.base_color and self.texture in PROCEDURAL_TEXTURES:
            raise ValueError(f"invert_height: the built-in {self.texture!r} has its own height field")
        return self


class DropletsSection(_Section):
    count: int = Field(30, ge=0, le=10_000_000)
    """Droplets present at the start."""
    radius: RadiusRange = (0.0015, 0.004)
    """[min, max] contact radius a in metres, drawn uniformly (10 um to 5 cm)."""
    contact_angle: float = Field(70.0, gt=0, lt=180)
    """Contact angle theta in degrees (water on glass 20-50, on stone or paint 60-90)."""
    region: tuple[tuple[UnitInterval, UnitInterval], tuple[UnitInterval, UnitInterval]] = (
        (0.05, 0.95),
        (0.55, 0.95),
    )
    """[[u0, u1], [v0, v1]]: where droplets start, in surface uv (v = 1 is the top edge)."""
    ior: float = Field(1.333, ge=1.0, le=3.0)
    """Index of refraction of the droplets (water 1.333)."""

    @model_validator(mode="after")
    def _ordered(self) -> DropletsSection:
        _check_range("radius", self.radius)
        for axis, (lo, hi) in zip("uv", self.region):
            if lo > hi:
                raise ValueError(f"region: {axis} range [{lo}, {hi}] is reversed")
        return self


def _physics_tag(value: Any) -> str | None:
    """The model a [physics] table or config object is for (absent: the paper's; None: not a name)."""
    tag = value.get("model", DEFAULT_MODEL) if isinstance(value, dict) else getattr(value, "model", None)
    return tag if isinstance(tag, str) else None


Physics = Annotated[
    Union[tuple(Annotated[config, Tag(name)] for name, config in CONFIGS.items())],  # noqa: UP007
    Discriminator(_physics_tag),
]
"""[physics]: one config class per model (`pipeline/sim/models/*_config.py`), chosen by `model`."""


def key_owners(section: str, key: str) -> list[str]:
    """The models that alone read `section.key`; empty when every model reads it."""
    if section == "physics":
        if key == "model":
            return []
        owners = [name for name, config in CONFIGS.items() if key in config.model_fields]
        return [] if len(owners) == len(CONFIGS) else owners
    return [name for name, c in CONFIGS.items() if section in c.OWN_KEYS or f"{section}.{key}" in c.OWN_KEYS]


def _given_keys(value: Any) -> list[str]:
    if isinstance(value, dict):
        return list(value)
    if isinstance(value, BaseModel):
        return sorted(value.model_fields_set)
    return []


class RainSection(_Section):
    rate: float = Field(0.0, ge=0, le=1e6)
    """physical: rain drops arriving per m^2 per second (model.md 4.9; 0 = none); on a curved surface per
    m^2 of its shadow on the ground (it lands by sky-facing area)."""
    radius: RadiusRange = (0.0003, 0.0015)
    """physical: [min, max] contact radius of arriving drops, metres, drawn uniformly."""
    beads: int = Field(0, ge=0, le=10_000_000)
    """physical: static beads on the surface at the start (small drops that move only once merged)."""
    bead_radius: RadiusRange = (0.0002, 0.0008)
    """physical: [min, max] contact radius of the beads, metres."""
    condensation: float = Field(0.0, ge=0, le=0.01)
    """physical: water condensing onto the drops, metres of water per second over each drop's
    footprint (a cold bottle in humid air: about 1e-7; a shot in time-lapse: more; 0 = none, 4.16)."""

    @model_validator(mode="after")
    def _ordered(self) -> RainSection:
        for key in ("radius", "bead_radius"):
            _check_range(key, getattr(self, key))
        return self


class VehicleSection(_Section):
    """physical: the car the surface rides on (model.md 4.10, 4.9): its air pushes the drops and the rain
    meets it faster. Speed 0 (the default) is a parked car: the shot is as without this section."""

    speed: float = Field(0.0, ge=0, le=400)
    """physical: the car's speed, km/h (as drivers and simulators give it; 100 km/h = 27.8 m/s)."""
    direction: Vec3 | None = None
    """physical: the direction the car drives in, world (any length but 0); default: horizontal, the way
    the surface's outward normal faces at its centre (a windshield meets the air head on), -y where
    that normal is vertical."""
    critical_weber: float = Field(7.9, gt=0, le=100)
    """physical: the Weber number rho_air U^2 V^(1/3) / gamma at which the car's air blows a drop off a
    level plate (White and Schmucker 2021: 7.9); sets the drag coefficient of the moving car's air
    instead of physics.drag_coefficient (model.md 4.10)."""

    @model_validator(mode="after")
    def _direction(self) -> VehicleSection:
        if self.direction is not None and math.hypot(*self.direction) < 1e-9:
            raise ValueError("direction: must not be the zero vector")
        return self


class TrailSection(_Section):
    resolution: int = Field(1024, ge=8, le=16384)
    """Texels of the wetness map on the longer side of the surface."""
    wet_roughness: UnitInterval = 0.05
    """Roughness (alpha) of the surface where fully wet."""
    dry_roughness: UnitInterval = 0.6
    """Roughness (alpha) of the dry surface."""
    wet_darkening: UnitInterval = 0.25
    """Fraction by which a fully wet surface darkens its base colour."""
    wet_coat: UnitInterval = 1.0
    """Strength of the clear water-film coat where fully wet (follows W as it dries; 0 = no coat)."""
    wet_model: Literal["film", "porous"] = "film"
    """How wetness changes the base colour: `film` (paint, glass: darkened by wet_darkening, the coat adds
    gloss) or `porous` (brick, stone: water in the pores and the film over them, Lekner & Dorf 1988 and
    Jensen et al. 1999: darker and more saturated; wet_darkening is not used)."""
    pane_film: float = Field(2e-5, ge=0, le=1e-3)
    """pane: thickness, metres, of the water film where fully wet (its slopes bend the reflections at a
    track's edges and slightly bend what shows through, render/wetglass.py; wet glass reflects less:
    air|water|glass instead of air|glass); 0 = no film (plain glass)."""
    pane_breakup: UnitInterval = 0.5
    """pane: film thickness, as a fraction of a fresh track's centre, below which the film breaks up and
    draws back onto the most wettable spots of the pinning field (lowest receding angle, model.md 6):
    the residue along a track; 0 = an even film that never breaks up. Render only."""
    pore_scattering: float = Field(0.5, gt=0, le=1)
    """porous: the grains' scattering with water in the pores over dry (water lowers the index contrast)."""
    drying_time: float | None = Field(None, gt=0, le=1e6)
    """physical: time constant tau in seconds of the trail drying, W *= exp(-t / tau) (model.md 4.11; a film
    below 5% of a fresh centre's is gone, so a track narrows); none = permanent."""


MAX_RESOLUTION = 16384
"""Frames are at most this many pixels on a side (a 16384^2 frame's film alone is 4 GiB)."""
Pixels = Annotated[int, Field(ge=1, le=MAX_RESOLUTION)]


class RenderSection(_Section):
    spp: int = Field(64, ge=1, le=1_000_000)
    """Samples per pixel."""
    resolution: tuple[Pixels, Pixels] = (640, 360)
    """[width, height] of the frames in pixels."""
    variant: Literal["auto", "cuda", "llvm", "scalar"] = "auto"
    """Mitsuba variant: auto picks cuda, else llvm (if libLLVM is usable), else scalar."""
    max_depth: int = Field(12, ge=1, le=1024)
    """Path depth; light through a droplet and back needs at least 8."""
    aovs: bool = False
    """Also write depth (Z), normals (N), albedo and a droplet mask into each EXR."""
    ray_depth: bool = False
    """With aovs, also write the distance along each pixel's camera ray as `depth.T` (float32), beside
    the planar depth Z (distance along the camera's view axis)."""
    denoise: bool = False
    """Denoise each frame with Intel Open Image Denoise (albedo and normal AOVs as guides); the
    noisy beauty stays in the EXR as the layer `noisy`. A frame of more than 64 spp then renders
    in passes of 64 (with noise_threshold, in its rounds' passes), and its pixels keep their render
    where the noise measured (the spread of the passes, or of the samples of a split frame of one
    pass of 64) is below the error the denoiser adds: every pixel with split, else those of 128 spp
    and more (docs/rendering.md; the header's `denoiseRenderKept`: the mean weight the render got)."""
    droplet_geometry: Literal["auto", "caps", "spheres", "mesh"] = "auto"
    """Droplet pool: `caps`, one merged mesh of smooth caps shaped by the simulation (lengthened
    along the heading, narrower rear, volume kept; round without shape state); analytic, round
    `spheres`; or one merged `mesh` of round low-poly spheres (144 flat-shaded triangles per
    droplet); auto: caps."""
    transparent_shadows: bool = True
    """Use the droplet-aware integrator `droplet_path`, whose shadow rays pass droplets with their
    Fresnel transmittance; false: Mitsuba's `path` (droplets cast black shadows under a sun)."""
    motion_vectors: bool = False
    """Also write motion vectors from the simulation (`forward.u/v`, `backward.u/v`, float32,
    pixels, u right and v up as Nuke reads them): each drop's move to the next and from the
    previous frame projected through the camera (a wiper's, its blade's); the surface is static (zero)."""
    cryptomatte: bool = False
    """Also write Cryptomatte mattes (Psyop spec 1.1, layer `CryptoObject`, six ranks):
    `drop_<id>` per drop (ids stable over the shot), `surface`, `pane`, `backplate`, `wiper_<k>`."""

    sampler: SamplerName = "multijitter"
    """Mitsuba sampler (render/samplers.py): `independent` (uniform random), `stratified`,
    `multijitter`, `orthogonal` or `ldsampler` (low discrepancy). `ldsampler` and `orthogonal`
    render a multiple of 4 spp (spp rounds up; the frame header says so)."""
    clamp: float | None = Field(None, gt=0, le=1e9)
    """Firefly clamp: a path sample's RGB radiance is scaled down so its largest channel is at most
    this (biased: energy is lost; named in the frame header). None: unbiased. Needs
    transparent_shadows (droplet_path does the clamping)."""
    split: bool = True
    """Split a camera path where it first meets a drop or the pane (through a pane also at the next
    such interface, inside the drop): follow both the reflected and the refracted light, each
    weighted by its Fresnel energy, instead of one at random (unbiased; at 64 spp the RMSE 0.47 of
    choosing at random on the default shot, 0.36 on window_rain, for 1.1-1.6x the time;
    docs/rendering.md). It is droplet_path's: with transparent_shadows = false, or in the scalar
    variant, it is off."""
    noise_threshold: float | None = Field(None, gt=0, le=1)
    """Adaptive sampling (docs/rendering.md, samples where the noise is): a tile of pixels stops
    sampling once every pixel's estimated noise (the standard error of its mean luminance over the
    square root of that luminance, from the spread of its passes) is under this; `spp` is then the
    most a pixel gets.
    None: every pixel gets `spp`."""
    min_spp: int = Field(32, ge=2, le=1_000_000)
    """With noise_threshold: the samples every pixel gets before its noise is first estimated."""

    @property
    def splits(self) -> bool:
        """Whether camera paths split (render.split where droplet_path renders)."""
        return self.split and self.transparent_shadows

    @model_validator(mode="after")
    def _consistent(self) -> RenderSection:
        if self.ray_depth and not self.aovs:
            raise ValueError("ray_depth is written beside Z, which needs aovs = true")
        if self.clamp is not None and not self.transparent_shadows:
            raise ValueError("clamp: needs transparent_shadows = true (the clamp is droplet_path's)")
        if self.noise_threshold is not None and self.min_spp > self.spp:
            raise ValueError(f"min_spp ({self.min_spp}) is more than spp ({self.spp}), the most a pixel gets")
        # orthogonal renders in passes of 4 (render/samplers.py) and a frame has at most 2^15
        # pass seeds (render/loop.py PASS_SEED_STRIDE): 131072 spp.
        if self.sampler == "orthogonal" and self.spp > ORTHOGONAL_MAX_SPP:
            raise ValueError(
                f"spp: at most {ORTHOGONAL_MAX_SPP} with sampler = 'orthogonal' (it renders in passes of 4), "
                f"got {self.spp}"
            )
        return self


class CameraSection(_Section):
    position: Vec3 | None = None
    """Camera position in metres; default: in front of the surface, framing it."""
    target: Vec3 | None = None
    """Point looked at; default: the surface centre."""
    up: Vec3 | None = None
    """Up vector of the image; default: up the slope of the surface (world +z on a wall)."""
    fov: float = Field(40.0, ge=1e-3, le=179)
    """Horizontal field of view in degrees (0.001 to 179)."""
    framing: Literal["fit", "fill"] = "fit"
    """Default camera (no position): `fit` shows the whole surface, `fill` crops it to fill the frame."""
    aperture: Annotated[float, Field(gt=0, le=1)] | None = None
    """Lens aperture radius in metres; with focus_distance makes a thin-lens (defocus) camera."""
    focus_distance: Annotated[float, Field(gt=0, le=1e4)] | None = None
    """Distance in metres to the plane in focus (thin lens)."""

    @model_validator(mode="after")
    def _lens_pair(self) -> CameraSection:
        if (self.aperture is None) != (self.focus_distance is None):
            raise ValueError("aperture and focus_distance go together (a thin-lens camera needs both)")
        return self


class LightSection(_Section):
    type: Literal["studio", "sunsky", "envmap", "constant"] = "studio"
    """studio: a large window light plus a dim sky; sunsky; envmap (an image); constant."""
    radiance: float = Field(1.0, ge=0, le=1e6)
    """Scale of the light, 1 = a normally exposed frame (studio: window radiance / 5; constant: its
    radiance; envmap: scale of the image; sunsky: scale of sun and sky, 1 = twice Mitsuba's units)."""
    environment: float = Field(0.15, ge=0, le=1e6)
    """studio: radiance of the dim uniform environment around the window."""
    window_size: tuple[Annotated[float, Field(gt=0, le=100)], Annotated[float, Field(gt=0, le=100)]] = (0.6, 0.8)
    """studio: [width, height] of the window light in metres."""
    window_position: Vec3 | None = None
    """studio: window centre in metres; default: up and to the side of the camera."""
    envmap: str | None = None
    """envmap: image path (EXR, or an 8/16-bit PNG/JPEG/TIFF read as sRGB) relative to the shot file."""
    sun_direction: Vec3 | None = None
    """sunsky: direction towards the sun (world, Z up); default from the time and place."""
    latitude: float = Field(48.0, ge=-90, le=90)
    """sunsky: degrees north."""
    longitude: float = Field(11.0, ge=-180, le=180)
    """sunsky: degrees east."""
    timezone: float = Field(1.0, ge=-12, le=14)
    """sunsky: hours from UTC."""
    date: tuple[
        Annotated[int, Field(ge=1900, le=2100)], Annotated[int, Field(ge=1, le=12)], Annotated[int, Field(ge=1, le=31)]
    ] = (2026, 6, 21)
    """sunsky: [year, month, day]."""
    hour: float = Field(15.0, ge=0, lt=24)
    """sunsky: local time in hours."""
    turbidity: float = Field(3.0, ge=1, le=10)
    """sunsky: atmospheric turbidity."""
    facing: float = Field(180.0, ge=0, lt=360)
    """sunsky with time and place: compass direction in degrees (0 north, 90 east) the surface's
    outward normal faces; 180 = south, sunlit around midday in the northern hemisphere."""
    sun_scale: float = Field(1.0, ge=0, le=1e6)
    """sunsky: scale of the sun relative to the sky (0 = sky only)."""
    fill: float = Field(0.0, ge=0, le=1e6)
    """sunsky: radiance of a window fill light placed like the studio window (0 = none)."""

    @model_validator(mode="after")
    def _consistent(self) -> LightSection:
        if self.type == "envmap" and not self.envmap:
            raise ValueError("envmap: type = 'envmap' needs an image path")
        if self.sun_direction is not None and math.hypot(*self.sun_direction) < 1e-6:
            raise ValueError("sun_direction: is zero (it points towards the sun)")
        try:
            datetime.date(*self.date)
        except ValueError as exc:
            raise ValueError(f"date: {list(self.date)} is not a calendar date ({exc})") from None
        return self


class BackgroundSection(_Section):
    image: str | None = None
    """Pane: backplate image (EXR, or an 8/16-bit PNG/JPEG/TIFF read as sRGB) relative to the shot file,
    an emitting rectangle behind the pane; none: the light's sky/envmap shows through."""
    distance: float = Field(3.0, gt=0, le=1e4)
    """Pane: metres from the pane to the backplate, on the side away from the camera."""
    width: float | None = Field(None, gt=0, le=1e5)
    """Pane: backplate width in metres (height from the image's aspect); default: fills the view."""
    radiance: float = Field(1.0, ge=0, le=1e6)
    """Pane: scale of the backplate's emitted radiance (1 = the image's values)."""


class WiperSection(_Section):
    """One `[[wiper]]` (model.md 4.17): a straight blade on an arm turning about a pivot in the chart."""

    name: str = Field("", max_length=NAME_MAX, pattern=r"^([A-Za-z0-9][A-Za-z0-9_.-]*)?$")
    """Label in sim/obstacles.json (default `wiper_1`, `wiper_2`, ... in file order)."""
    pivot: tuple[float, float] = (0.5, 0.0)
    """[u, v] of the arm's pivot in the surface's chart (it may lie off the chart, below the glass)."""
    length: float = Field(0.5, gt=0, le=10)
    """Metres of blade."""
    offset: float = Field(0.05, ge=0, le=10)
    """Metres from the pivot to where the blade starts (the bare arm)."""
    rest: float = Field(0.0, ge=-360, le=360)
    """Degrees: the blade's angle at rest, in the chart from +u counter-clockwise."""
    sweep: float = Field(90.0, ge=-360, le=360)
    """Degrees the blade turns from rest and back (negative: clockwise); not 0."""
    cycles_per_minute: float = Field(45.0, gt=0, le=600)
    """Wiping speed: one cycle is out and back (period 60 / cycles_per_minute + pause seconds)."""
    pause: float = Field(0.0, ge=0, le=3600)
    """Seconds the blade rests between cycles (intermittent wiping; 0 = continuous)."""
    start: float = Field(0.0, ge=-1e5, le=1e5)
    """Seconds into its period the wiper is at t = 0 (two wipers out of step, or one that waits)."""

    @model_validator(mode="after")
    def _turns(self) -> WiperSection:
        if self.sweep == 0:
            raise ValueError("sweep: is 0 (the blade would never move)")
        for key in self.pivot:
            if not math.isfinite(key) or abs(key) > 100:
                raise ValueError(f"pivot: {list(self.pivot)} lies too far from the chart (|u|, |v| <= 100)")
        return self


class Shot(_Section):
    """A whole shot. `source` is the file it came from (not a TOML key)."""

    shot: ShotSection = ShotSection()
    surface: SurfaceSection = SurfaceSection()
    droplets: DropletsSection = DropletsSection()
    physics: Physics = CONFIGS[DEFAULT_MODEL]()
    rain: RainSection = RainSection()
    vehicle: VehicleSection = VehicleSection()
    trail: TrailSection = TrailSection()
    render: RenderSection = RenderSection()
    camera: CameraSection = CameraSection()
    light: LightSection = LightSection()
    background: BackgroundSection = BackgroundSection()
    wiper: tuple[WiperSection, ...] = ()
    """Windshield wipers, one `[[wiper]]` table each (model.md 4.17); none by default."""

    @model_validator(mode="before")
    @classmethod
    def _models_keys(cls, data: Any) -> Any:
        """A key the chosen model does not read is refused, naming the model that reads it."""
        if not isinstance(data, dict):
            return data
        model = _physics_tag(data.get("physics", {}))
        if not isinstance(model, str) or model not in CONFIGS:
            return data  # the union names the bad model
        for section, value in data.items():
            if section in _ARRAY_SECTIONS:
                continue  # tables of their own, read by every model
            for key in _given_keys(value):
                owners = key_owners(section, key)
                if owners and model not in owners:
                    them = ", ".join(f'"{o}"' for o in owners)
                    raise ValueError(
                        f'{section}.{key}: read only by model{"s" if len(owners) > 1 else ""} {them}, not "{model}"'
                    )
        return data

    @model_validator(mode="after")
    def _views(self) -> Shot:
        """What each section allows alone but the scene cannot be built from (checked here so that
        `droplets check` catches everything `render` would trip on)."""
        kind = surface_kind(self.surface)
        cam = self.camera
        target = cam.target if cam.target is not None else (0.0, 0.0, 0.0)
        up = cam.up if cam.up is not None else tuple(kind.default_up())
        if math.hypot(*up) < 1e-9:
            raise ValueError("camera.up: is zero")
        if cam.position is not None:
            view = [t - p for t, p in zip(target, cam.position)]
            if math.hypot(*view) < 1e-6:
                raise ValueError("camera.position: equals the target (the camera looks nowhere)")
        else:
            # The default camera looks straight at the surface (render/scene.py camera_placement),
            # so a given up along the surface normal leaves its image without an up.
            view = list(kind.default_view_direction())
            self._check_default_camera()
        cross = _cross(view, up)
        if math.hypot(*cross) < 1e-6 * math.hypot(*view) * math.hypot(*up):
            which = "the viewing direction" if cam.position else "the default camera's view"
            raise ValueError(f"camera.up: is parallel to {which} (the image has no up)")
        self._check_trail_texels()
        self._check_wipers()
        window = self.light.window_position
        if window is not None and math.dist(window, target) < 1e-3:
            raise ValueError("light.window_position: is at the camera target (the window must face it from afar)")
        if self.background.image and self.surface.material != "pane":
            raise ValueError("background.image: needs surface.material = 'pane' (an opaque surface hides it)")
        return self

    def _check_default_camera(self) -> None:
        """The default camera frames the surface from a distance set by fov: it must stand where
        the render sees (past the near clip by the drops' height, short of the far clip)."""
        cam = self.camera
        distance = surface_kind(self.surface).camera_distance(cam.fov, self.render.resolution, cam.framing)
        near, far = 10 * CAMERA_NEAR, CAMERA_FAR
        if not near <= distance <= far:
            raise ValueError(
                f"camera.fov: {cam.fov:g} degrees puts the default camera {distance:.3g} m from the surface, "
                f"outside the {near:g}-{far:g} m the render sees (change fov, or give camera.position)"
            )

    def _check_wipers(self) -> None:
        """A blade must lie on the chart for part of its sweep (one wholly off it wipes nothing)."""
        for i, wiper in enumerate(self.wiper):
            w, h = self.surface.size
            px, py = wiper.pivot[0] * w, wiper.pivot[1] * h
            angles = np.radians(wiper.rest + wiper.sweep * np.linspace(0.0, 1.0, 181))
            along = wiper.offset + wiper.length * np.linspace(0.0, 1.0, 101)
            x = px + along[None, :] * np.cos(angles)[:, None]
            y = py + along[None, :] * np.sin(angles)[:, None]
            if not np.any((x >= 0) & (x <= w) & (y >= 0) & (y <= h)):
                raise ValueError(
                    f"wiper[{i}]: its blade never touches the {w:g} x {h:g} m surface "
                    f"(pivot, offset, length, rest and sweep put it wholly off the chart)"
                )

    def _check_trail_texels(self) -> None:
        """Every surface map reaches Mitsuba as a bitmap of at least 2x2 texels; the wetness map
        (and the roughness, colour and coat maps made from it) gets `trail.resolution` texels on
        the longer side (`texels.longer_side_shape`, as sim/trail.py trail_shape), so a long thin
        surface can leave its short side a single texel."""
        size, resolution = self.surface.size, self.trail.resolution
        short = min(longer_side_shape(size, resolution, minimum=0))
        if short >= 2:
            return
        needed = math.ceil(1.5 * max(size) / min(size))
        while min(longer_side_shape(size, needed, minimum=0)) < 2:
            needed += 1
        fix = f"raise it to {needed} or more" if needed <= MAX_RESOLUTION else "make surface.size less elongated"
        raise ValueError(
            f"trail.resolution: {resolution} texels on the longer side leave the {size[0]:g} x {size[1]:g} m "
            f"surface {short} across its short side, and the render's maps need 2 ({fix})"
        )

    # --- derived quantities, used by several stages -----------------------------------------
    @property
    def dt(self) -> float:
        """The physical substep in seconds."""
        return 1.0 / (self.shot.fps * self.shot.substeps)

    def texture_path(self) -> Path | None:
        """The texture file, or None for a built-in texture (paths are absolute once loaded)."""
        tex = self.surface.texture
        return None if tex in BUILTIN_TEXTURES else Path(tex)

    def to_toml_dict(self) -> dict[str, Any]:
        """Every key the shot's model reads with its value (defaults filled in), ready for TOML
        (None values omitted)."""
        return _drop_none(self._read_keys(self.model_dump(mode="json")))

    def _read_keys(self, dumped: dict[str, Any]) -> dict[str, Any]:
        """`dumped` without the sections and keys the shot's model does not read."""
        model = self.physics.model
        out: dict[str, Any] = {}
        for section, values in dumped.items():
            if section in _ARRAY_SECTIONS:
                if values:  # none: left out, so shots without them read as before
                    out[section] = values
                continue
            kept = {k: v for k, v in values.items() if model in key_owners(section, k) or not key_owners(section, k)}
            if section == "surface":  # a shape's chart size comes from its own keys
                kept = {k: v for k, v in kept.items() if (self.surface.shape in shape_owners(k) or not shape_owners(k))
                        and k not in KINDS[self.surface.shape].UNREAD}
            if kept or not values:
                out[section] = kept
        return out

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_toml_dict())

    def simulation_key(self) -> str:
        """Hash of everything the simulation output depends on (render settings excluded),
        so changing spp or the camera never re-simulates."""
        data = {k: v for k, v in self.model_dump(mode="json").items() if k in _SIMULATION_SECTIONS}
        # Hashed as the flat [physics] of before the split into one config per model (every
        # model's defaults, then this shot's keys), so existing simulation folders stay current.
        flat: dict[str, Any] = {}
        for config in CONFIGS.values():
            flat.update(config().model_dump(mode="json"))
        data["physics"] = flat | data["physics"]
        # Frames only add to the end and the name only labels: neither changes a simulated frame.
        data["shot"] = {k: v for k, v in data["shot"].items() if k not in ("name", "frames")}
        data["surface"] = {k: v for k, v in data["surface"].items() if k not in _RENDER_SURFACE_KEYS}
        # Keys of other shapes, unset, are left out: a shape added later keeps the others' keys.
        data["surface"] = {k: v for k, v in data["surface"].items()
                           if not (v is None and shape_owners(k) and self.surface.shape not in shape_owners(k))}
        if self.wiper:  # hashed only when there are wipers, so every other shot keeps its key
            data["wiper"] = [w.model_dump(mode="json") for w in self.wiper]
        if self.surface.shape == DEFAULT_SHAPE:  # hashed only off the plane, so plane shots keep their key
            data["surface"] = {k: v for k, v in data["surface"].items()
                               if k != "shape" and DEFAULT_SHAPE in (shape_owners(k) or [DEFAULT_SHAPE])}
        data["trail"] = {k: v for k, v in data["trail"].items() if k not in _RENDER_TRAIL_KEYS}
        if self.vehicle.speed == 0:  # a parked car changes nothing: hashed only when it drives
            del data["vehicle"]
        if self.surface.material == "pane":  # a pane's simulation also writes sim/wettability.exr
            data["pane"] = True
        data["version"] = SIMULATION_VERSION
        kind = surface_kind(self.surface)
        if kind.curved:  # hashed only there, so plane shots keep their key
            data["curved_chart_version"] = CURVED_CHART_VERSION
        tex = self.texture_path()
        if tex is not None:
            data["texture_sha256"] = hashlib.sha256(tex.read_bytes()).hexdigest()
        for key in PBR_KEYS:
            image = getattr(self.surface, key)
            if image:
                data[f"{key}_sha256"] = _sha256_or_none(Path(image))
        for key in surface_kind(self.surface).PATH_KEYS:
            data[f"{key}_sha256"] = _sha256_or_none(Path(getattr(self.surface, key)))
        affinity_map = getattr(self.physics, "affinity_map", None)
        if affinity_map:
            data["affinity_map_sha256"] = _sha256_or_none(Path(affinity_map))
        blob = json.dumps(data, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def render_key(self, simulation_key: str) -> str:
        """Hash of everything a rendered frame depends on: its simulation (by that simulation's
        key) and the render, camera and light settings. The Mitsuba variant is left out: it is
        where a frame was made, recorded in its header, not what it shows."""
        dumped = self.model_dump(mode="json")
        data = {k: v for k, v in dumped.items() if k in ("render", "camera", "light", "background")}
        data["render"] = {k: v for k, v in data["render"].items() if k != "variant"}
        # Passes added later hash only when on, so frames made before them keep their key.
        data["render"]["split"] = self.render.splits
        for key in _RENDER_KEYS_HASHED_WHEN_ON:
            if not data["render"][key]:
                del data["render"][key]
        if self.render.noise_threshold is None:  # min_spp is read only by adaptive sampling
            del data["render"]["noise_threshold"], data["render"]["min_spp"]
        if self.render.denoise:  # a denoised frame keeps its render where cleaner (render/denoise.py);
            # 2: split, a frame of one pass does too (its samples' spread); 3 (2 unsplit): the probe
            # of what OIDN passes runs only where it can pay (denoise.probe_pays)
            data["denoise_keeps_render"] = 3 if self.render.splits else 2
        if self.render.splits:  # its branches draw their samples in another order than at first
            data["split_version"] = SPLIT_VERSION
        if self.render.aovs:  # Z became planar (was the ray distance): such frames render again
            data["depth"] = "planar"
        data["surface"] = {k: dumped["surface"][k] for k in _RENDER_SURFACE_KEYS}
        if self.surface.material == "pane":  # hashed only where read, so other shots keep their key
            data["trail"] = {k: dumped["trail"][k] for k in _RENDER_TRAIL_KEYS}
        data["simulation_key"] = simulation_key
        data["version"] = RENDER_VERSION
        if self.light.envmap:
            data["envmap_sha256"] = _sha256_or_none(Path(self.light.envmap))
        if self.background.image:
            data["background_sha256"] = _sha256_or_none(Path(self.background.image))
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]

    def with_overrides(self, section: str, **values: Any) -> Shot:
        """A copy with some keys of one section replaced, validated like the file was."""
        merged = self._read_keys(self.model_dump(mode="python"))
        if section == "physics" and values.get("model", self.physics.model) != self.physics.model:
            # Another model: the keys of this one that it does not read go.
            fields = CONFIGS[values["model"]].model_fields if values["model"] in CONFIGS else {}
            merged["physics"] = {k: v for k, v in merged["physics"].items() if k in fields}
        merged[section] = {**merged.get(section, {}), **values}
        shot = Shot.model_validate(merged)
        return shot


_RENDER_KEYS_HASHED_WHEN_ON = ("motion_vectors", "cryptomatte", "ray_depth", "split")
_SIMULATION_SECTIONS = ("shot", "surface", "droplets", "physics", "rain", "vehicle", "trail")
# Sections that are arrays of tables (`[[wiper]]`): a tuple of sections, not one.
_ARRAY_SECTIONS = ("wiper",)
# Surface keys only the render reads: in the render key, not the simulation's.
_RENDER_SURFACE_KEYS = ("material", "pane_ior")
# Trail keys only the render reads (a pane's residue): in a pane's render key, not the simulation's.
_RENDER_TRAIL_KEYS = ("pane_breakup",)


def _sha256_or_none(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _cross(a: Any, b: Any) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    return value


def _lists_to_tuples(value: Any) -> Any:
    """TOML arrays arrive as lists; strict validation wants the fixed-length tuples declared."""
    if isinstance(value, dict):
        return {k: _lists_to_tuples(v) for k, v in value.items()}
    if isinstance(value, list):
        return tuple(_lists_to_tuples(v) for v in value)
    return value


def _format_loc(loc: tuple[Any, ...]) -> str:
    text = ""
    for item in loc:
        text += f"[{item}]" if isinstance(item, int) else (f".{item}" if text else str(item))
    return text or "(top level)"


def _known_keys(loc: tuple[Any, ...]) -> list[str]:
    """The valid keys at the place an unknown key was found, for a 'did you mean' hint."""
    if loc[:1] == ("physics",) and len(loc) == 2:
        return list(_physics_fields())
    model: type[BaseModel] = Shot
    for item in loc[:-1]:
        if isinstance(item, int):
            continue  # an index into an array of tables
        field = model.model_fields.get(str(item))
        if str(item) in _ARRAY_SECTIONS:
            model = WiperSection
            continue
        if field is None or not (isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel)):
            return []
        model = field.annotation
    return list(model.model_fields)


def _physics_fields() -> dict[str, Any]:
    """Every model's [physics] fields, `model` first, each once (the first model's wins)."""
    fields: dict[str, Any] = {}
    for config in CONFIGS.values():
        fields.update({k: v for k, v in config.model_fields.items() if k not in fields})
    return fields


def _describe(error: dict[str, Any]) -> tuple[str, str]:
    loc = tuple(error["loc"])
    tag = None
    if loc[:1] == ("physics",) and len(loc) > 1 and loc[1] in CONFIGS:
        tag, loc = loc[1], (loc[0], *loc[2:])  # the union's tag is not a key
    if error["type"] in ("union_tag_invalid", "union_tag_not_found"):
        if not isinstance(error.get("input"), dict):
            return _format_loc(loc), "Input should be a table of keys"
        expected = " or ".join(repr(name) for name in CONFIGS)
        return _format_loc((*loc, "model")), f"Input should be {expected}"
    if len(loc) == 1 and loc[0] in _ARRAY_SECTIONS and error["type"] == "tuple_type":
        return loc[0], f"Input should be an array of tables ([[{loc[0]}]], one per {loc[0]})"
    if error["type"] == "extra_forbidden":
        known = list(CONFIGS[tag].model_fields) if tag is not None and len(loc) == 2 else _known_keys(loc)
        hint = difflib.get_close_matches(str(loc[-1]), known, n=1)
        reason = "unknown key" + (f" (did you mean '{hint[0]}'?)" if hint else "")
        return _format_loc(loc), reason
    msg = error["msg"].removeprefix("Value error, ")
    # A cross-field validator names its key at the start of its message ("radius: ...").
    head, sep, rest = msg.partition(": ")
    if sep and error["type"] == "value_error" and " " not in head:
        loc = (*loc, head)
        msg = rest
    return _format_loc(loc), msg


def _shape_paths(data: dict[str, Any], source: str | Path) -> dict[str, Any]:
    """The [surface] shape's file keys made absolute, relative to the shot file (the working folder
    for a shot with no file): its chart size is read from the file during validation."""
    surface = data.get("surface")
    if not isinstance(surface, dict) or surface.get("shape", DEFAULT_SHAPE) not in KINDS:
        return data
    base = Path(source).parent if str(source) != "<shot>" else Path.cwd()
    keys = KINDS[surface.get("shape", DEFAULT_SHAPE)].PATH_KEYS
    given = {k: str((base / surface[k]).absolute()) for k in keys if isinstance(surface.get(k), str)}
    return {**data, "surface": {**surface, **given}} if given else data


def parse_shot(data: dict[str, Any], source: str | Path = "<shot>") -> Shot:
    """Validate a parsed TOML document; raises ShotError naming the file, key and reason."""
    try:
        return Shot.model_validate(_lists_to_tuples(_shape_paths(data, source)))
    except ValidationError as exc:
        key, reason = _describe(exc.errors()[0])
        raise ShotError(f"{source}: {key}: {reason}") from None


def load_shot(path: str | Path, texture_required: bool = True) -> Shot:
    """Read, validate and resolve a shot file: paths become absolute, files must be readable.

    `texture_required=False` is for rendering a finished simulation, whose folder already holds
    the surface maps: the texture file may since have gone."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ShotError(f"{path}: cannot read shot file: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ShotError(f"{path}: not a text file (expected UTF-8 TOML)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ShotError(f"{path}: malformed TOML: {exc}") from None
    shot = parse_shot(data, path)
    if "shot" not in data or "name" not in data.get("shot", {}):
        shot = shot.with_overrides("shot", name=_safe_name(path.stem))
    return _resolve_files(shot, path, texture_required)


def _safe_name(stem: str) -> str:
    """A valid shot name from a file name: other characters become `_`, at most NAME_MAX long."""
    cleaned = "".join(c if c.isascii() and (c.isalnum() or c in "_.-") else "_" for c in stem)[:NAME_MAX]
    return cleaned if cleaned[:1].isalnum() else ("shot" + cleaned)[:NAME_MAX]


def _resolve_files(shot: Shot, path: Path, texture_required: bool = True) -> Shot:
    """Make file paths absolute (relative to the shot file) and check that they can be read."""
    base = path.resolve().parent
    if shot.texture_path() is not None:
        tex = _resolve(base / shot.surface.texture, path, "surface.texture")
        if texture_required:
            _check_image(tex, path, "surface.texture")
        shot = shot.with_overrides("surface", texture=str(tex))
    for key in PBR_KEYS:
        if getattr(shot.surface, key):
            image = _resolve(base / getattr(shot.surface, key), path, f"surface.{key}")
            if texture_required:
                _check_image(image, path, f"surface.{key}")
            shot = shot.with_overrides("surface", **{key: str(image)})
    if getattr(shot.physics, "affinity_map", None):
        amap = _resolve(base / shot.physics.affinity_map, path, "physics.affinity_map")
        _check_image(amap, path, "physics.affinity_map")
        shot = shot.with_overrides("physics", affinity_map=str(amap))
    if shot.light.envmap:
        env = _resolve(base / shot.light.envmap, path, "light.envmap")
        _check_image(env, path, "light.envmap")
        shot = shot.with_overrides("light", envmap=str(env))
    if shot.background.image:
        plate = _resolve(base / shot.background.image, path, "background.image")
        _check_image(plate, path, "background.image")
        shot = shot.with_overrides("background", image=str(plate))
    return shot


def _resolve(image: Path, shot_path: Path, key: str) -> Path:
    try:
        return image.resolve(strict=False)
    except (OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop (Python < 3.13)
        raise ShotError(f"{shot_path}: {key}: cannot resolve {image}: {exc}") from None


def _check_image(image: Path, shot_path: Path, key: str) -> None:
    try:
        found = image.is_file()
    except OSError as exc:
        raise ShotError(f"{shot_path}: {key}: cannot open {image}: {exc.strerror or exc}") from None
    if not found:
        raise ShotError(f"{shot_path}: {key}: file not found: {image}")
    try:
        pixels = read_image(image)
    except ImageError as exc:
        raise ShotError(f"{shot_path}: {key}: {image}: {exc}") from None
    except Exception as exc:  # any other decoder failure means the same thing to the user
        first_line = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ShotError(f"{shot_path}: {key}: cannot read image {image}: {first_line}") from None
    rows, cols = pixels.shape[:2]
    if min(rows, cols) < 2:
        raise ShotError(f"{shot_path}: {key}: {image} is {cols}x{rows} pixels; at least 2x2 are needed")
    if not np.isfinite(pixels).all():
        raise ShotError(f"{shot_path}: {key}: {image} has NaN or infinite pixels")
    if (pixels < 0).any():
        raise ShotError(f"{shot_path}: {key}: {image} has negative pixels (colours and radiance are >= 0)")


def key_reference() -> str:
    """Markdown tables of every shot key with its default and meaning (`droplets keys`, docs/keys.md)."""
    lines: list[str] = []
    for section, field in Shot.model_fields.items():
        lines += ["", f"**[{section}]**", "", "| key | default | meaning |", "|---|---|---|"]
        if section in _ARRAY_SECTIONS:
            lines[-4] = f"**[[{section}]]** (one table each)"
        fields = (_physics_fields() if section == "physics"
                  else WiperSection.model_fields if section in _ARRAY_SECTIONS else field.annotation.model_fields)
        for key, info in fields.items():
            default = info.default
            if section == "physics" and key == "model":
                info = Field(DEFAULT_MODEL, description=MODEL_DOC)
            if default is None:
                shown = "(none)"
            else:
                shown = json.dumps(default)  # numbers, strings, booleans, arrays: as TOML writes them
            meaning = " ".join((info.description or "").split()).replace("|", "\\|")
            lines.append(f"| `{key}` | `{shown}` | {meaning} |")
    return "\n".join(lines[1:]) + "\n"
