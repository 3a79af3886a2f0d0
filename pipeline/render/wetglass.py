"""`wetglass`: a glass pane with a water film on its camera side (model.md 6, 8), a Mitsuba BSDF in
Python. The film is a thin water wedge: its top is tilted by the film's slope, its bottom (water|glass)
and the glass's far face are flat, so it reflects, lets through and bends light like a thin prism.

Local frame: the surface's shading frame, z = the pane's normal towards the camera (the film's side),
x = +u, y = +v (the rectangle's tangent frame, model.md 8). The `film` texture holds, per texel,
(coverage c, dh/du, dh/dv): where the film is (0..1, a texel's fraction) and its thickness's slope
(metres per metre). Every lobe is a delta: no eval, no pdf, and the stochastic part is the choice of
one lobe by its energy. Five lobes, each with its direction:

- dry glass (weight 1 - c): Mitsuba's `thindielectric`: reflection about z with the slab's
  2R/(1 + R), straight through with the rest.
- wet glass (weight c), light arriving on the film's side: reflection off the film's top, mirrored
  about the film normal n_f; reflection off the flat faces below, seen back out through the wedge
  (refracted in at n_f, mirrored about z, refracted out at n_f); transmission, refracted into water
  at n_f and out through the flat faces (the glass slab has parallel faces: it shifts a ray, it does
  not turn it, so water -> glass -> air is water -> air at a flat face), which turns the ray by about
  (n_w - 1) x slope towards the thicker film.
- wet glass, light arriving from behind: the same three mirrored (flat faces first).

Energies: Fresnel per polarisation at each interface (s and p apart, averaged at the end), the flat
faces' two interfaces combined incoherently, (Ra + Rb - 2 Ra Rb) / (1 - Ra Rb), and the film's
interreflections summed, R1 + (1 - R1) RF (1 - R1') / (1 - R1' RF) for the back reflection and
(1 - R1)(1 - RF) / (1 - R1' RF) for the transmission (they add up to one; every bounce after the
first is sent along the first's direction, an error of second order in R). Total internal
reflection: at the far face (grazing light in the water) the transmission is zero and its energy
goes to the back reflection; light trapped both ways (both faces reflecting totally) is given to the
top reflection, so energy is kept. Zero slope gives the flat stack exactly (mirror about z, straight
through), so a still film turns nothing.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from .plugins import register_python_plugin

NAME = "wetglass"
# Below this cosine between the incoming light and the film's tilted top the facet is turned away
# from the light (grazing light on a steep bead): the film's top is then taken as flat.
MIN_FACING = 1e-4


def fresnel_sp(cos_i, eta):
    """(Rs, Rp, cos_t): reflectances for s and p polarised light meeting an interface at cos_i >= 0
    from index n_i towards n_t = eta n_i, and the transmitted cosine; total internal reflection gives
    (1, 1, 0)."""
    sin2_t = (1.0 - cos_i * cos_i) / (eta * eta)
    tir = sin2_t >= 1.0
    cos_t = dr.safe_sqrt(1.0 - sin2_t)
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return dr.select(tir, 1.0, rs * rs), dr.select(tir, 1.0, rp * rp), cos_t


def refract(d, m, eta):
    """The propagation direction after a ray travelling along unit d crosses an interface of unit
    normal m (on the incident side: d . m < 0) into a medium eta times denser (Snell, vector form:
    t = d / eta + (cos_i / eta - cos_t) m). Meaningless where light is totally reflected."""
    cos_i = -dr.dot(d, m)
    cos_t = dr.safe_sqrt(1.0 - (1.0 - cos_i * cos_i) / (eta * eta))
    return d / eta + (cos_i / eta - cos_t) * m


def mirror(w, m):
    """w mirrored about the unit normal m: 2 (w . m) m - w."""
    return 2.0 * dr.dot(w, m) * m - w


def combine(ra, rb):
    """Two interfaces' reflectances combined incoherently (no absorption between them):
    (Ra + Rb - 2 Ra Rb) / (1 - Ra Rb); 1 where either reflects totally."""
    den = 1.0 - ra * rb
    return dr.select(den > 1e-12, (ra + rb - 2.0 * ra * rb) / dr.maximum(den, 1e-12), 1.0)


def _film_split(r1, rf, r1_back):
    """(A, B, T) energies of light meeting an interface of reflectance r1 before the flat part rf,
    r1_back the first interface's reflectance met from inside on the way back: A = r1 reflected at
    once, B back out after the film's interreflections, T through."""
    den = 1.0 - r1_back * rf
    ok = den > 1e-7
    inv = 1.0 / dr.maximum(den, 1e-7)
    b = dr.select(ok, (1.0 - r1) * rf * (1.0 - r1_back) * inv, 0.0)
    t = dr.select(ok, (1.0 - r1) * (1.0 - rf) * inv, 0.0)
    a = dr.select(ok, r1, 1.0)  # trapped both ways: kept as the top's reflection
    return a, b, t


def wet_lobes(wi, slope_u, slope_v, n_air: float, n_water: float, n_glass: float, deflect: bool = True):
    """The wet pane's three lobes for light arriving along -wi (local frame, wi pointing away):
    ((dir, energy) x 3) = back reflection off the first interface met, back reflection from beyond it,
    transmission; energies averaged over s and p. Pure drjit: testable without a scene.
    deflect = False sends the transmission straight through (what a test removes to show the bend)."""
    z = mi.Vector3f(0.0, 0.0, 1.0)
    n_f = dr.normalize(mi.Vector3f(-slope_u, -slope_v, 1.0))
    still = (slope_u == 0.0) & (slope_v == 0.0)
    eta_w = n_water / n_air  # air -> water
    d0 = -wi
    front = wi.z > 0.0

    # Light from the film's side: the tilted top first.
    m = dr.select(dr.dot(wi, n_f) > MIN_FACING, n_f, z)
    r1s, r1p, _ = fresnel_sp(dr.dot(wi, m), eta_w)
    t1 = refract(d0, m, eta_w)  # in the water, going down
    rws, rwp, cos_g = fresnel_sp(-t1.z, n_glass / n_water)
    rgs, rgp, _ = fresnel_sp(cos_g, n_air / n_glass)  # total at grazing light: the far face
    rfs, rfp = combine(rws, rgs), combine(rwp, rgp)
    up = mi.Vector3f(t1.x, t1.y, -t1.z)  # mirrored by the flat faces
    cos_up = dr.dot(up, m)
    r1bs, r1bp, _ = fresnel_sp(dr.maximum(cos_up, 0.0), 1.0 / eta_w)
    trapped_up = cos_up <= 0.0
    r1bs, r1bp = dr.select(trapped_up, 1.0, r1bs), dr.select(trapped_up, 1.0, r1bp)
    fa_s, fb_s, ft_s = _film_split(r1s, rfs, r1bs)
    fa_p, fb_p, ft_p = _film_split(r1p, rfp, r1bp)
    front_a = mirror(wi, m)
    front_b = refract(up, -m, 1.0 / eta_w)
    front_t = refract(t1, z, 1.0 / eta_w)

    # Light from behind: the flat faces first (air -> glass -> water), then the film's top from inside.
    cos0 = dr.abs(wi.z)
    ras, rap, cos_g0 = fresnel_sp(cos0, n_glass / n_air)
    rbs, rbp, _ = fresnel_sp(cos_g0, n_water / n_glass)
    rfs0, rfp0 = combine(ras, rbs), combine(rap, rbp)
    t0 = refract(d0, -z, eta_w)  # in the water, going up
    cos_top = dr.dot(t0, n_f)
    facing = cos_top > MIN_FACING
    m0 = dr.select(facing, n_f, z)
    cos_top = dr.select(facing, cos_top, t0.z)
    r2s, r2p, _ = fresnel_sp(cos_top, 1.0 / eta_w)  # total where the tilted top is steep enough
    down = t0 - 2.0 * dr.dot(t0, m0) * m0  # reflected off the top, going down
    cos_down = -down.z
    rws2, rwp2, cos_g2 = fresnel_sp(dr.maximum(cos_down, 0.0), n_glass / n_water)
    rgs2, rgp2, _ = fresnel_sp(cos_g2, n_air / n_glass)
    rf2s, rf2p = combine(rws2, rgs2), combine(rwp2, rgp2)
    trapped_down = cos_down <= 0.0
    rf2s, rf2p = dr.select(trapped_down, 1.0, rf2s), dr.select(trapped_down, 1.0, rf2p)
    ba_s, bb_s, bt_s = _film_split(rfs0, r2s, rf2s)
    ba_p, bb_p, bt_p = _film_split(rfp0, r2p, rf2p)
    back_a = mirror(wi, z)
    back_b = refract(down, z, 1.0 / eta_w)
    back_t = refract(t0, -m0, 1.0 / eta_w)

    flat_r = mirror(wi, z)
    through = -wi
    dir_a = dr.select(front, front_a, back_a)
    dir_b = dr.select(still, flat_r, dr.select(front, front_b, back_b))
    dir_t = dr.select(still, through, dr.select(front, front_t, back_t))
    if not deflect:
        dir_t = through
    e_a = 0.5 * dr.select(front, fa_s + fa_p, ba_s + ba_p)
    e_b = 0.5 * dr.select(front, fb_s + fb_p, bb_s + bb_p)
    e_t = 0.5 * dr.select(front, ft_s + ft_p, bt_s + bt_p)
    return (dir_a, e_a), (dir_b, e_b), (dir_t, e_t)


def dry_reflectance(cos_i, n_air: float, n_glass: float):
    """Mitsuba's `thindielectric`: the slab's 2R / (1 + R), R the unpolarised Fresnel of one face."""
    r = mi.fresnel(dr.abs(cos_i), n_glass / n_air)[0]
    return 2.0 * r / (1.0 + r)


def bsdf_class() -> type:
    """The BSDF class, defined on first use: `mi.BSDF` exists only once a variant is set (the render
    modules are imported before that)."""

    class WetGlass(mi.BSDF):
        """Thin glass under a water film of varying thickness (the module's header). Properties:
        `film` (texture: coverage, dh/du, dh/dv), `int_ior` (the glass), `ext_ior` (air), `water_ior`,
        `deflect` (bool, default true: false sends the film's transmission straight, for tests)."""

        def __init__(self, props: mi.Properties):
            super().__init__(props)
            self.film = props.get("film")
            self.n_glass = float(props.get("int_ior", 1.5))
            self.n_air = float(props.get("ext_ior", 1.000277))
            self.n_water = float(props.get("water_ior", 1.333))
            self.deflect = bool(props.get("deflect", True))
            reflection = mi.BSDFFlags.DeltaReflection | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
            transmission = mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
            # Texture-driven, not differentiable: a pane's film is data updated per frame.
            self.m_components = [reflection, transmission]
            self.m_flags = reflection | transmission

        def lobes(self, si, active=True):
            """[(direction, energy, is_transmission)] x 5 at si, energies summing to one."""
            film = self.film.eval(si, active)
            c = dr.clip(film[0], 0.0, 1.0)
            wi = si.wi
            (da, ea), (db, eb), (dt, et) = wet_lobes(
                wi, film[1], film[2], self.n_air, self.n_water, self.n_glass, self.deflect
            )
            r_dry = dry_reflectance(wi.z, self.n_air, self.n_glass)
            return [
                (mirror(wi, mi.Vector3f(0.0, 0.0, 1.0)), (1.0 - c) * r_dry, False),
                (da, c * ea, False),
                (db, c * eb, False),
                (-wi, (1.0 - c) * (1.0 - r_dry), True),
                (dt, c * et, True),
            ]

        def sample(self, ctx, si, sample1, sample2, active=True):
            has_r = ctx.is_enabled(mi.BSDFFlags.DeltaReflection, 0)
            has_t = ctx.is_enabled(mi.BSDFFlags.DeltaTransmission, 1)
            lobes = [(d, e, t) for d, e, t in self.lobes(si, active) if (has_t if t else has_r)]
            bs = dr.zeros(mi.BSDFSample3f)
            if not lobes:
                return bs, mi.Spectrum(0.0)
            total = mi.Float(0.0)
            for _, e, _ in lobes:
                total += e
            u = sample1 * total
            # The chosen lobe: the first whose running sum exceeds u; the last lobe with any energy
            # when rounding puts u at the very top.
            wo, energy, trans = lobes[0][0], lobes[0][1], mi.Bool(lobes[0][2])
            for d, e, t in lobes[1:]:
                wo, energy, trans = (dr.select(e > 0.0, d, wo), dr.select(e > 0.0, e, energy),
                                     dr.select(e > 0.0, mi.Bool(t), trans))
            before = mi.Float(0.0)
            for d, e, t in lobes:  # lobe i owns [sum of the energies before it, + its own): disjoint
                after = before + e
                pick = (u >= before) & (u < after) & (e > 0.0)
                wo, energy = dr.select(pick, d, wo), dr.select(pick, e, energy)
                trans = dr.select(pick, mi.Bool(t), trans)
                before = after
            ok = active & (total > 0.0)
            bs.wo = wo
            bs.pdf = dr.select(ok, energy / dr.maximum(total, 1e-30), 0.0)
            bs.eta = 1.0
            bs.sampled_type = dr.select(trans, mi.UInt32(+mi.BSDFFlags.DeltaTransmission),
                                        mi.UInt32(+mi.BSDFFlags.DeltaReflection))
            bs.sampled_component = dr.select(trans, mi.UInt32(1), mi.UInt32(0))
            return bs, dr.select(ok, mi.Spectrum(total), mi.Spectrum(0.0))

        def eval(self, ctx, si, wo, active=True):
            return mi.Spectrum(0.0)

        def pdf(self, ctx, si, wo, active=True):
            return mi.Float(0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return mi.Spectrum(0.0), mi.Float(0.0)

        def traverse(self, callback):
            callback.put("film", self.film, mi.ParamFlags.NonDifferentiable)

        def parameters_changed(self, keys):
            pass

        def to_string(self):
            return f"WetGlass[int_ior={self.n_glass}, water_ior={self.n_water}, deflect={self.deflect}]"

    return WetGlass


def register() -> str:
    """Register `wetglass` for the current variant (idempotent); returns the plugin name."""
    return register_python_plugin("bsdf", NAME, bsdf_class)
