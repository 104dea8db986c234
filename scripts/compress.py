# -*- coding: utf-8 -*-
"""Isostatic compression of a random fiber network: the entanglement transition.

The reference protocol (Rodney, Fivel & Dendievel, PRL 95, 108004 (2005)): N_F straight
fibers of alpha nodes placed and oriented at random in a cubic periodic cell; the cell is
shrunk in increments, each fiber translated rigidly with its centre on the affine map, then
relaxed statically. Prints one line per increment and writes DIR/compress.csv,
DIR/summary.json and DIR/compress.png; checkpoints DIR/checkpoint.npz after every increment
(resume with --resume DIR). One process at a time writes into DIR (DIR/compress.lock).

Run:  yade scripts/compress.py [options]          (GUI: the fibers move in the 3D view)
      yade -j2 -n -x scripts/compress.py [options] (headless, two threads)
      /usr/bin/python3 scripts/compress.py [options] (without yade)
      yade-batch scripts/compress.table scripts/compress.py  (one run per table line)

In a yade-batch run the parameters come from the job's line of the table
(yade.utils.readParamsFromTable): the columns are the options' names as in summary.json
(alpha, fibers, seed, rho0, rho1, increment, unload, stresses, relax, quenchRule, tol, steps, KS, KB, KI,
effectiveDiameter, stabilityTol, retain, overlap, trace, freeStop, checkpointEvery, out, plot,
quiet, crosslinkAt, crosslinkFraction, KX), values are Python expressions (strings quoted: relax='quench'); options given on the
command line win. Without an 'out' column a job writes into out/batch/DESCRIPTION.

--resume DIR continues the run in DIR with the parameters of DIR/summary.json. Options given
with it must agree with those, except: --threads, --quiet, --no-plot and --checkpoint-every
(free), and --rho1 larger than the run's (extends the compression: the increments go on from
the old rho1 to the new one, then any --unload and --stresses follow; refused once unloading
or stress control has begun). Any other option that differs is refused with a message.

Errors (bad values, a locked or unwritable output directory, a full disk, an unstable model, an
unreachable stress target) end the job with one line 'compress.py: error: ...' and exit status 2.
"""
import argparse
import errno
import json
import math
import numbers
import os
import sys

import yadefiber
from yadefiber import compress as C

# The default scene: the reference's alpha = 20, N_F = 400 network through the whole
# entanglement transition (rho alpha 2.4 -> 8) in 3 % density steps.
# The relaxation defaults are the library's (yadefiber.compress.TOLERANCE, MAX_STEPS,
# STABILITY_TOLERANCE, RETAIN_FRACTION), defined and justified there.
DEFAULTS = dict(alpha=20, fibers=400, seed=1, rho0=0.12, rho1=0.4, increment=0.03, relax="fire", quenchRule="node", tol=C.TOLERANCE,
                steps=C.MAX_STEPS, KS=1.0, KB=1.0, KI=1.0, effectiveDiameter=0.996,
                stabilityTol=C.STABILITY_TOLERANCE, retain=C.RETAIN_FRACTION, out="out/compress")

#: Largest cell edge (units of D) of the initial network: beyond it double precision resolves
#: positions more coarsely than 1e-10 D, and contact overlaps are lost in rounding.
MAX_CELL_EDGE = 1e6

#: Options that may be given with --resume whatever the run's parameters (they change how the
#: job runs, not what it computes).
RESUME_FREE = ("threads", "quiet", "plot", "checkpointEvery", "resume", "out")
#: The files a run writes into its directory.
OUTPUT_FILES = ("compress.csv", "summary.json", "trace.csv", "compress.png", "checkpoint.npz")


class UsageError(ValueError):
    """A command-line parameter is invalid (the message names it)."""


class FlagAwareFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows '(default: ...)' for options that take a value; flags say in their own help what
    they change, so '(default: True)' for --no-plot does not appear."""

    def _get_help_string(self, action):
        if action.nargs == 0:
            return action.help
        return super()._get_help_string(action)


def buildParser(suppress=False):
    """The option parser; with suppress, options not given are absent from the result (to tell
    which were given)."""
    p = argparse.ArgumentParser(prog="compress.py", description=__doc__.split("\n\n")[0],
                                formatter_class=FlagAwareFormatter)
    d = DEFAULTS

    def add(*flags, default=None, **kw):
        p.add_argument(*flags, default=argparse.SUPPRESS if suppress else default, **kw)
    add("--alpha", type=int, default=d["alpha"], help="aspect ratio = nodes per fiber (integer >= 2)")
    add("--fibers", type=int, default=d["fibers"], help="number of fibers N_F (>= 1)")
    add("--seed", type=int, default=d["seed"], help="random seed of the initial network (>= 0)")
    add("--rho0", type=float, default=d["rho0"], help="initial relative density, in (0, 1)")
    add("--rho1", type=float, default=d["rho1"], help="final relative density, in (0, 1), > rho0; with --resume, a "
        "larger value extends the run's compression")
    add("--increment", type=float, default=d["increment"],
        help="relative density increment per step, in (0, 1); a schedule may have at most %d increments"
             % C.MAX_SCHEDULE)
    add("--unload", action="store_true", default=False, help="after reaching rho1, decompress back to rho0")
    add("--stresses", type=str, default=None,
        help="comma-separated target pressures (K_B/D^3) reached by stress control after the strain schedule, "
             "e.g. 1e-4,1e-3; the density stays in [rho0, %g], an unreachable target ends the run with an error"
             % C.STRESS_RHO_MAX)
    add("--relax", choices=["fire", "quench"], default=d["relax"],
        help="static relaxation: FIRE 2.0, or the reference quenched velocity Verlet")
    add("--quench-rule", dest="quenchRule", default=d["quenchRule"],
        help="with --relax quench: 'node' zeroes a node's velocity where F.v < 0 (the reference's rule), "
             "'component' each velocity component where F_c v_c < 0")
    add("--tol", type=float, default=d["tol"],
        help="residual max|F| D/K_B ending an increment's relaxation (> 0; 0 with --relax quench runs the whole "
             "--steps budget like the reference)")
    add("--steps", type=int, default=d["steps"],
        help="step budget per increment (>= 2, <= %d; reference 2000000)" % C.MAX_STEP_BUDGET)
    add("--KS", type=float, default=d["KS"], help="stretch stiffness (>= 0, energy)")
    add("--KB", type=float, default=d["KB"], help="bending stiffness (>= 0, energy)")
    add("--KI", type=float, default=d["KI"], help="Hertz interaction stiffness (>= 0, energy)")
    add("--effective-diameter", dest="effectiveDiameter", type=float, default=d["effectiveDiameter"],
        help="contact distance in units of D, in (0, 1]")
    add("--stability-tol", dest="stabilityTol", type=float, default=d["stabilityTol"],
        help="an unconverged increment is 'stable' (transition criterion) when its contacts per fiber changed by at "
             "most this fraction between the middle and the end of its budget")
    add("--stability-retain", dest="retain", type=float, default=d["retain"],
        help="an increment is 'stable' (the reference's end of the transition) only when its relaxation keeps at "
             "least this fraction of the contacts present right after the affine map, in [0, 1]")
    add("--no-overlap", dest="overlap", action="store_false", default=True,
        help="start from a non-overlapping random sequential addition instead of the reference's independent random "
             "placement (overlaps allowed, removed by the first relaxation); the non-overlapping start jams later "
             "(first z >= 1 at alpha rho 5.83 instead of 4.88 for the default scene) [overlap start unless given]")
    add("--trace", action="store_true", default=False,
        help="record contacts per fiber, E/N_F, pressure and max|F| at log-spaced steps inside every increment (1, "
             "1.25, 1.6, 2, ... 8 x 10^k) in DIR/trace.csv; with --relax quench the run also checkpoints inside an "
             "increment and --resume continues it exactly [off unless given]")
    add("--free-stop", dest="freeStop", type=float, default=None,
        help="with --trace: end an increment early at a trace point where it has no contact and its residual "
             "max|F| D/K_B is below this (the reference protocol: 1e-10) [never unless given]")
    add("--checkpoint-every", dest="checkpointEvery", type=float, default=60.0,
        help="with --trace and --relax quench: seconds between checkpoints inside an increment (>= 0)")
    add("--lengths", default=None,
        help="polydisperse fibers: a length distribution instead of --alpha: 'A:W,A:W,...' (aspect ratios A with "
             "number weights W, e.g. 20:1,50:1), 'uniform:MIN:MAX' or 'lognormal:MEDIAN:SIGMA[:MIN:MAX]' "
             "(yadefiber.polydisperse) [monodisperse --alpha unless given]")
    add("--uniaxial", default=None, choices=["x", "y", "z"],
        help="compress along this axis only (yadefiber.mechanics.FiberUniaxialCompressor): the lateral cell fixed "
             "(oedometric), or held at --lateral-stress (triaxial); --rho0/--rho1/--increment as for the isostatic "
             "compression [isostatic unless given]")
    add("--lateral-stress", dest="lateralStress", type=float, default=None,
        help="with --uniaxial: the lateral stress to hold (K_B/D^3, > 0, positive in compression) [oedometric unless "
             "given]")
    add("--shear-modulus", dest="shearModulus", action="store_true", default=False,
        help="measure the shear modulus G (relaxed and affine, yadefiber.mechanics.ShearProbe: simple shear +-gamma "
             "in xy from the state relaxed further, FIRE to 1e-7) of every increment with z >= 1 [off unless given]")
    add("--shear-gamma", dest="shearGamma", type=float, default=1e-3,
        help="with --shear-modulus: the shear amplitude gamma, in (0, 0.5)")
    add("--pores", action="store_true", default=False,
        help="measure the pore space of every increment (yadefiber.pores: porosity, largest empty sphere, mean "
             "inscribed sphere; needs the cubic cell of isostatic compression) [off unless given]")
    add("--crosslink-at", dest="crosslinkAt", type=float, default=None,
        help="cross-link the contacts of the relaxed state of the first loading increment at or beyond this relative "
             "density, in (0, 1) (FiberNetwork.crossLink: permanent springs KX/2 ((r - r0)/D)^2, r0 the distance "
             "then; drawn with --seed); the run goes on with the bonds [never unless given]")
    add("--crosslink-fraction", dest="crosslinkFraction", type=float, default=1.0,
        help="with --crosslink-at: the share of the contacts bonded, in (0, 1]")
    add("--KX", type=float, default=1.0, help="with --crosslink-at: cross-link stiffness (>= 0, energy)")
    add("--threads", type=int, default=None, help="OpenMP threads (default: yade -jN or all cores)")
    add("--out", default=d["out"], help="output directory")
    add("--resume", metavar="DIR", default=None,
        help="continue the interrupted run in DIR from its checkpoint, with the parameters of DIR/summary.json; "
             "other options given must agree with those, except --threads, --quiet, --no-plot, --checkpoint-every "
             "(free) and a larger --rho1 (extends the compression)")
    add("--no-plot", dest="plot", action="store_false", default=True, help="do not write compress.png "
        "[plot unless given]")
    add("--quiet", action="store_true", default=False, help="no progress lines")
    return p


def parseArgs(argv):
    """(namespace with every option, set of the options given on the command line)."""
    a = buildParser().parse_args(argv)
    return a, set(vars(buildParser(suppress=True).parse_args(argv)))


# ---- yade-batch ---------------------------------------------------------------------------
#: Table columns (the options' dest names) and the type of value each takes.
TABLE_TYPES = dict(alpha=int, fibers=int, seed=int, rho0=float, rho1=float, increment=float, unload=bool,
                   stresses=str, relax=str, quenchRule=str, tol=float, steps=int, KS=float, KB=float, KI=float,
                   effectiveDiameter=float, stabilityTol=float, retain=float, overlap=bool, trace=bool,
                   freeStop=float, checkpointEvery=float, threads=int, out=str, plot=bool, quiet=bool,
                   lengths=str, uniaxial=str, lateralStress=float, shearModulus=bool, shearGamma=float, pores=bool,
                   crosslinkAt=float, crosslinkFraction=float, KX=float)


def tableValue(name, v):
    """A yade-batch table value as the option's type, else UsageError naming the column."""
    t = TABLE_TYPES[name]
    if name == "stresses" and isinstance(v, (tuple, list, numbers.Real)) and not isinstance(v, bool):
        v = ",".join(repr(float(x)) for x in (v if isinstance(v, (tuple, list)) else [v]))
    ok = (v is None and name in ("stresses", "freeStop", "threads", "lengths", "uniaxial", "lateralStress",
                                 "crosslinkAt")) or (
        isinstance(v, bool) if t is bool else isinstance(v, str) if t is str else
        isinstance(v, numbers.Integral) and not isinstance(v, bool) if t is int else
        isinstance(v, numbers.Real) and not isinstance(v, bool))
    if not ok:
        raise UsageError("invalid table column %s = %r: must be %s" % (
            name, v, {int: "an integer", float: "a number", bool: "True or False", str: "a quoted string"}[t]))
    return float(v) if t is float and v is not None else v


def readTable(a, given):
    """Inside a yade-batch job: apply the job's table line (yade.utils.readParamsFromTable) to
    the options not given on the command line; returns the columns applied. Outside: {}."""
    spec = os.environ.get("YADE_BATCH", "")
    if not (insideYade() and spec):
        return {}
    from yade import utils, O
    defaults = {k: getattr(a, k) for k in TABLE_TYPES}
    try:
        utils.readParamsFromTable(noTableOk=True, **defaults)
        line = int(spec.rsplit(":", 1)[1])
        cols = [c for c in utils.TableParamReader(spec.rsplit(":", 1)[0]).paramDict()[line]
                if c != "description" and not c.startswith("!")]
    except NameError as e:
        raise UsageError("yade-batch table %s: %s (the columns are the options' names: %s)"
                         % (spec, e, ", ".join(TABLE_TYPES))) from None
    except (OSError, ValueError, KeyError, IndexError, SyntaxError, RuntimeError) as e:
        raise UsageError("yade-batch table %s: cannot read its line (%s: %s)" % (spec, type(e).__name__, e)) from None
    import yade.params.table as table
    applied = {}
    for c in cols:
        if c not in given:
            setattr(a, c, tableValue(c, getattr(table, c)))
            applied[c] = getattr(a, c)
    if "out" not in applied and "out" not in given:
        a.out = os.path.join("out", "batch", O.tags["description"].replace("/", "_") or "line%d" % line)
        applied["out"] = a.out
    return applied


# ---- parameters -----------------------------------------------------------------------------
def validate(a):
    """Check every parameter and the plan before any work or output; UsageError naming the
    option, its value and what is allowed."""
    def need(ok, name, value, allowed):
        if not ok:
            raise UsageError("invalid --%s = %r: %s" % (name, value, allowed))
    fin = lambda v: isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
    isint = lambda v: isinstance(v, numbers.Integral) and not isinstance(v, bool)
    need(isint(a.alpha) and a.alpha >= 2, "alpha", a.alpha, "must be an integer >= 2")
    need(isint(a.fibers) and a.fibers >= 1, "fibers", a.fibers, "must be an integer >= 1")
    need(isint(a.seed) and 0 <= a.seed < 2 ** 64, "seed", a.seed, "must be an integer in [0, 2^64)")
    need(fin(a.rho0) and 0 < a.rho0 < 1, "rho0", a.rho0, "must be in (0, 1)")
    need(fin(a.rho1) and 0 < a.rho1 < 1, "rho1", a.rho1, "must be in (0, 1)")
    need(a.rho0 < a.rho1, "rho1", a.rho1, "must be > rho0 = %r for a compression" % a.rho0)
    need(fin(a.increment) and 0 < a.increment < 1, "increment", a.increment, "must be in (0, 1)")
    edge = (math.pi * (3 * a.alpha - 1) / 12 * a.fibers / a.rho0) ** (1 / 3)  # the monodisperse one
    need(edge <= MAX_CELL_EDGE, "rho0", a.rho0, "the initial cell edge would be %.3g D (N_F = %d fibers of alpha = %d "
         "nodes at this density), more than the %g D allowed (beyond it double precision resolves positions more "
         "coarsely than 1e-10 D); use a higher density" % (edge, a.fibers, a.alpha, MAX_CELL_EDGE))
    need(a.relax in ("fire", "quench"), "relax", a.relax, "must be 'fire' or 'quench'")
    need(a.quenchRule in ("node", "component"), "quench-rule", a.quenchRule, "must be 'node' or 'component'")
    need(a.quenchRule == "node" or a.relax == "quench", "quench-rule", a.quenchRule, "needs --relax quench")
    # --tol is the integrator's tolerance: its range is the integrator's own (its parameter
    # table), checked by constructing it
    relaxer = yadefiber.FireIntegrator if a.relax == "fire" else yadefiber.QuenchedVerletIntegrator
    try:
        relaxer(tolerance=a.tol)
    except (ValueError, TypeError) as e:
        allowed = str(e).split(": ", 1)[-1]
        raise UsageError("invalid --tol = %r: %s (the tolerance of %s, --relax %s)" % (a.tol, allowed, relaxer.__name__,
                                                                                     a.relax)) from None
    need(isint(a.steps) and 2 <= a.steps <= C.MAX_STEP_BUDGET, "steps", a.steps,
         "must be an integer >= 2 and <= %d" % C.MAX_STEP_BUDGET)
    for k in ("KS", "KB", "KI"):
        v = getattr(a, k)
        need(fin(v) and v >= 0, k, v, "must be finite and >= 0")
    need(a.KS > 0 or a.KB > 0 or a.KI > 0, "KB", a.KB, "at least one of KS, KB, KI must be > 0")
    need(fin(a.effectiveDiameter) and 0 < a.effectiveDiameter <= 1, "effective-diameter", a.effectiveDiameter,
         "must be in (0, 1] (units of D)")
    need(a.threads is None or (isint(a.threads) and a.threads >= 1), "threads", a.threads, "must be an integer >= 1")
    need(fin(a.stabilityTol) and 0 <= a.stabilityTol < 1, "stability-tol", a.stabilityTol, "must be in [0, 1)")
    need(fin(a.retain) and 0 <= a.retain <= 1, "stability-retain", a.retain, "must be in [0, 1]")
    need(a.freeStop is None or (fin(a.freeStop) and a.freeStop > 0), "free-stop", a.freeStop, "must be a residual > 0")
    need(fin(a.checkpointEvery) and a.checkpointEvery >= 0, "checkpoint-every", a.checkpointEvery,
         "must be a number of seconds >= 0")
    need(a.freeStop is None or a.trace, "free-stop", a.freeStop, "needs --trace (it is checked at the trace points)")
    need(isinstance(a.out, str) and a.out.strip() != "", "out", a.out, "must be a directory path")
    a.lengthSpec = None
    if a.lengths is not None:
        try:
            a.lengthSpec = parseLengths(a.lengths)
            from yadefiber import polydisperse
            dist = polydisperse.LengthDistribution(a.lengthSpec)
        except ValueError as e:
            raise UsageError("invalid --lengths = %r: %s" % (a.lengths, e)) from None
        need(a.overlap, "no-overlap", True, "the non-overlapping start is for monodisperse networks (--alpha)")
        a.lengthInfo = dist.describe()
    need(a.uniaxial in (None, "x", "y", "z"), "uniaxial", a.uniaxial, "must be x, y or z")
    need(a.lateralStress is None or (fin(a.lateralStress) and a.lateralStress > 0), "lateral-stress", a.lateralStress,
         "must be a stress > 0 (K_B/D^3)")
    need(a.lateralStress is None or a.uniaxial, "lateral-stress", a.lateralStress, "needs --uniaxial")
    need(not (a.uniaxial and (a.unload or a.stresses)), "uniaxial", a.uniaxial,
         "takes the loading schedule only (no --unload or --stresses)")
    need(not (a.uniaxial and a.lateralStress and a.trace), "trace", a.trace,
         "not with a triaxial test (--lateral-stress), which relaxes several times per increment")
    need(fin(a.shearGamma) and 0 < a.shearGamma < 0.5, "shear-gamma", a.shearGamma, "must be in (0, 0.5)")
    need(not (a.pores and a.uniaxial), "pores", a.pores, "needs a cubic cell: not with --uniaxial")
    need(a.crosslinkAt is None or (fin(a.crosslinkAt) and 0 < a.crosslinkAt < 1), "crosslink-at", a.crosslinkAt,
         "must be a relative density in (0, 1)")
    need(fin(a.crosslinkFraction) and 0 < a.crosslinkFraction <= 1, "crosslink-fraction", a.crosslinkFraction,
         "must be in (0, 1] (the share of the contacts bonded)")
    need(fin(a.KX) and a.KX >= 0, "KX", a.KX, "must be finite and >= 0")
    stresses = []
    if a.stresses:
        try:
            stresses = [float(s) for s in a.stresses.split(",")]
        except ValueError:
            raise UsageError("invalid --stresses = %r: must be comma-separated numbers" % a.stresses) from None
        need(all(fin(s) and s > 0 for s in stresses), "stresses", a.stresses, "target pressures must be > 0")
    a.stressList = stresses
    ends = getattr(a, "rho1Path", None) or [a.rho1]
    for r0, r1 in zip([a.rho0] + ends[:-1], ends):
        n = C.scheduleLength(r0, r1, a.increment)
        need(n <= C.MAX_SCHEDULE, "increment", a.increment, "the schedule from rho0 = %r to rho1 = %r would have %d "
             "increments, more than the limit of %d; use a larger increment" % (r0, r1, n, C.MAX_SCHEDULE))


def settingsOf(a):
    keys = ("alpha", "fibers", "seed", "rho0", "rho1", "increment", "unload", "stresses", "relax", "quenchRule", "tol",
            "steps",
            "KS", "KB", "KI", "effectiveDiameter", "stabilityTol", "retain", "overlap", "trace", "freeStop", "lengths",
            "uniaxial", "lateralStress", "shearModulus", "shearGamma", "pores", "crosslinkAt", "crosslinkFraction", "KX")
    s = {k: getattr(a, k) for k in keys}
    if getattr(a, "rho1Path", None) and len(a.rho1Path) > 1:
        s["rho1Path"] = list(a.rho1Path)  # an extended run: the successive rho1 (see schedule)
    return s


#: The parameters of summary.json with their value for runs written before the parameter existed.
PARAMETER_DEFAULTS = dict(quenchRule="node", trace=False, freeStop=None, rho1Path=None, lengths=None, uniaxial=None,
                          lateralStress=None, shearModulus=False, shearGamma=1e-3, pores=False, crosslinkAt=None, crosslinkFraction=1.0,
                          KX=1.0)


def parseLengths(text):
    """The --lengths text as a yadefiber.polydisperse specification (ValueError if malformed)."""
    parts = [t.strip() for t in str(text).split(":")]
    try:
        if parts[0] == "uniform" and len(parts) == 3:
            return {"name": "uniform", "min": int(parts[1]), "max": int(parts[2])}
        if parts[0] == "lognormal" and len(parts) in (3, 5):
            d = {"name": "lognormal", "median": float(parts[1]), "sigma": float(parts[2])}
            if len(parts) == 5:
                d.update(min=int(parts[3]), max=int(parts[4]))
            return d
        pairs = []
        for item in str(text).split(","):
            a, w = item.split(":")
            pairs.append((int(a), float(w)))
        return pairs
    except ValueError:
        raise ValueError("must be 'A:W,A:W,...', 'uniform:MIN:MAX' or 'lognormal:MEDIAN:SIGMA[:MIN:MAX]'") from None


def schedule(a):
    """(density, phase) of every strain-controlled increment of the run, in order: the load from
    rho0 to rho1 (through each rho1 of rho1Path for an extended run: from each end point the
    increments go on to the next), then with --unload back to rho0."""
    ends = getattr(a, "rho1Path", None) or [a.rho1]
    out = []
    for r0, r1 in zip([a.rho0] + ends[:-1], ends):
        out += [(r, "load") for r in C.densitySchedule(r0, r1, a.increment)]
    if a.unload:
        out += [(r, "unload") for r in C.densitySchedule(ends[-1], a.rho0, a.increment)]
    return out


def applyResume(a, given):
    """--resume DIR: the run's parameters from DIR/summary.json; options given with it are
    checked against them (see the module doc: free ones, --rho1 extension, else refused)."""
    out = a.resume
    if not isinstance(out, str) or out.strip() == "":
        raise UsageError("invalid --resume = %r: must be the directory of a run" % (out,))
    if not os.path.isdir(out):
        raise UsageError("invalid --resume = %r: %s" % (out, "not a directory" if os.path.exists(out)
                                                        else "no such directory"))
    summaryPath = os.path.join(out, "summary.json")
    try:
        with open(summaryPath) as f:
            saved = json.load(f)["parameters"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise UsageError("invalid --resume = %r: %s has no readable summary (%s)" % (out, summaryPath, e)) from None
    if "out" in given and os.path.realpath(a.out) != os.path.realpath(out):
        raise UsageError("invalid --out = %r with --resume %s: a resumed run writes into its own directory"
                         % (a.out, out))
    full = dict(PARAMETER_DEFAULTS)
    full.update(saved)
    extend = None
    for k in sorted(given - set(RESUME_FREE)):
        mine, theirs = getattr(a, k), full.get(k)
        if k == "rho1" and isinstance(theirs, float) and mine > theirs:
            extend = mine
            continue
        if mine != theirs:
            flag = "--" + {"effectiveDiameter": "effective-diameter", "stabilityTol": "stability-tol",
                           "retain": "stability-retain", "freeStop": "free-stop", "overlap": "no-overlap"}.get(k, k)
            raise UsageError("invalid %s = %r with --resume %s: the run has %s = %r (%s); only --threads, --quiet, "
                             "--no-plot, --checkpoint-every and a larger --rho1 (extending the compression) may be "
                             "given with --resume" % (flag, mine if k != "overlap" else not mine, out, k, theirs,
                                                      summaryPath))
    for k, v in full.items():
        setattr(a, k, v)
    a.out = out
    a.rho1Path = list(full["rho1Path"] or [full["rho1"]])
    if extend is not None:
        a.rho1Path.append(extend)
        a.rho1 = extend
    return extend


# ---- output ---------------------------------------------------------------------------------
class OutputError(OSError):
    """An output file or directory cannot be written (the message names the path and the reason)."""


def makeOutputDir(path):
    """Create the output directory; OutputError naming it and the reason."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise OutputError("cannot use --out %s: it exists and is not a directory" % path)
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        where = "" if e.filename in (None, path) else " (at %s)" % e.filename
        raise OutputError("cannot create the output directory %s%s: %s" % (path, where, e.strerror or e)) from None


def formatValue(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def writeCsv(path, rows):
    """DIR/compress.csv: one row per increment (yadefiber.compress.CSV_COLUMNS, then phase), atomically."""
    cols = C.CSV_COLUMNS + ["phase"]

    def fill(f):
        f.write(",".join(cols) + "\n")
        for r in rows:
            f.write(",".join(formatValue(r.get(c)) for c in cols) + "\n")
    C.writeAtomically(path, fill)


def writeTrace(path, traces):
    """DIR/trace.csv: one row per trace point (yadefiber.compress.TRACE_COLUMNS), atomically."""
    def fill(f):
        f.write(",".join(C.TRACE_COLUMNS) + "\n")
        for r in traces:
            f.write(",".join(formatValue(r[c]) for c in C.TRACE_COLUMNS) + "\n")
    C.writeAtomically(path, fill)


def writeSummary(path, a, comp, finished, stopped=None):
    summary = C.transitionSummary(comp.rows)
    summary.update({
        "alpha": a.alpha, "n_fibers": a.fibers, "seed": a.seed,
        "parameters": settingsOf(a),
        "criteria": C.criteriaText(a.retain, a.stabilityTol),
        "increments": len(comp.rows), "finished": finished,
        "wall_s_total": comp.wallTotal,
        "threads": yadefiber.numThreads(),
        "software": {"yadefiber": yadefiber.__version__, "python": sys.version.split()[0]},
    })
    if a.lengths:
        from yadefiber import polydisperse
        avg = polydisperse.averages(comp.net)
        summary["lengths"] = {"spec": a.lengths, "distribution": polydisperse.LengthDistribution(
            parseLengths(a.lengths)).describe(), "alpha_number": avg["number"],
            "alpha_length_weighted": avg["length_weighted"]}
        summary["alpha"] = avg["number"]  # alpha rho_c with the number-average aspect ratio
    if a.crosslinkAt is not None:
        # the increment whose relaxed state was bonded (its row records how many bonds were made)
        made = next((r for r in comp.rows if "crosslinks_made" in r), None)
        summary["crosslinks"] = {"at_density": a.crosslinkAt, "fraction": a.crosslinkFraction, "KX": a.KX,
                                 "seed": a.seed, "bonds": made["crosslinks_made"] if made else 0,
                                 "increment": made["increment"] if made else None,
                                 "density": made["density"] if made else None}
    if stopped:
        summary["stopped"] = stopped
    try:
        import yade.config
        summary["software"]["yade"] = yade.config.version
    except Exception:
        pass
    C.writeAtomically(path, lambda f: json.dump(summary, f, indent=2))
    return summary


class Progress:
    """One line per increment: density, contacts per fiber, E/N_F, pressure, steps, residual,
    elapsed time and the estimated time left (mean time per increment so far x strain-controlled
    increments left; '?' under stress control, whose number of increments is not known)."""

    def __init__(self, total, quiet):
        self.total, self.quiet = total, quiet

    def header(self):
        if not self.quiet:
            print("%4s %6s %8s %7s %10s %10s %7s %8s %5s %8s %8s" % (
                "inc", "phase", "rho", "z", "E/N_F", "P", "steps", "residual", "conv", "elapsed", "left"), flush=True)

    def left(self, row, elapsed):
        k = row["increment"]
        if row.get("phase", "load") == "stress" or k > self.total or k < 1:
            return None
        return elapsed / k * (self.total - k)

    def __call__(self, row, elapsed):
        if self.quiet:
            return
        left = self.left(row, elapsed)
        print("%4d %6s %8.5f %7.3f %10.3e %10.3e %7d %8.1e %5s %7.1fs %8s" % (
            row["increment"], row.get("phase", "load"), row["density"], row["contacts_per_fiber"],
            row["energy_per_fiber"], row["pressure"], row["steps"], row["residual"],
            "yes" if row["converged"] else "no", elapsed, "?" if left is None else "%.1fs" % left), flush=True)


def insideYade():
    return "yade.system" in sys.modules


def guiMode():
    if not insideYade() or os.environ.get("YADE_BATCH") is not None or not os.environ.get("DISPLAY"):
        return False
    import yade.runtime
    return not getattr(yade.runtime.opts, "nogui", True)


#: The lock of the output directory while this job runs (released at the end of the job).
LOCK = None


def main(argv):
    global LOCK
    a, given = parseArgs(argv)
    given |= set(readTable(a, given))
    extended = applyResume(a, given) if a.resume is not None else None
    validate(a)
    plan = schedule(a)
    if a.threads:
        yadefiber.setNumThreads(a.threads)
    if not a.resume:
        # the network before any output: a bad combination of values leaves no directory behind
        net = yadefiber.FiberNetwork.random(nFibers=a.fibers, alpha=a.lengthSpec or a.alpha, density=a.rho0,
                                            seed=a.seed, KS=a.KS, KB=a.KB, KI=a.KI, overlap=a.overlap)
    makeOutputDir(a.out)
    LOCK = C.DirectoryLock(a.out).acquire()
    stale = C.removeStaleTemporaries(a.out, OUTPUT_FILES)
    ckpt = os.path.join(a.out, "checkpoint.npz")
    csvPath, summaryPath = os.path.join(a.out, "compress.csv"), os.path.join(a.out, "summary.json")
    tracePath, pngPath = os.path.join(a.out, "trace.csv"), os.path.join(a.out, "compress.png")

    if a.resume:
        net, state = C.loadCheckpoint(ckpt)
        rows = state["rows"]
        if extended is not None and any(r.get("phase", "load") != "load" for r in rows):
            raise UsageError("invalid --rho1 = %r with --resume %s: the run has begun %s; a compression can be extended "
                             "only before its unloading or stress control" % (a.rho1, a.out, next(
                                 r["phase"] for r in rows if r.get("phase", "load") != "load")))
    else:
        rows = []
        for name in ("trace.csv", "compress.png"):  # a previous run's, which this run may not rewrite
            if os.path.exists(os.path.join(a.out, name)):
                os.unlink(os.path.join(a.out, name))
    kind, extra = C.FiberIsoCompressor, {}
    if a.uniaxial:
        from yadefiber.mechanics import FiberUniaxialCompressor
        kind, extra = FiberUniaxialCompressor, dict(axis=a.uniaxial, lateralStress=a.lateralStress)
    relaxer = C.makeRelaxer(a.relax, a.tol, **({"quenchRule": a.quenchRule} if a.relax == "quench" else {}))
    comp = kind(net, relax=a.relax, relaxer=relaxer, tolerance=a.tol, maxSteps=a.steps,
                effectiveDiameter=a.effectiveDiameter * net.D,
                checkpoint=ckpt, stabilityTolerance=a.stabilityTol, retainFraction=a.retain, trace=a.trace,
                freeStop=a.freeStop, checkpointEvery=a.checkpointEvery, **extra)
    if a.shearModulus:
        from yadefiber.mechanics import shearObserver
        comp.observers.append(shearObserver(gamma=a.shearGamma))
    if a.pores:
        from yadefiber import pores
        comp.observers.append(pores.observer(seed=a.seed))
    comp.rows = rows
    if a.resume:
        comp.traces, comp.partial, comp.stressControl = state["traces"], state["partial"], state["stressControl"]
        comp.wallTotal = state["wallTotal"]
    writeSummary(summaryPath, a, comp, False)  # parameters first: a killed run can be resumed
    if not a.resume:
        C.saveCheckpoint(ckpt, net, comp)
    writeCsv(csvPath, rows)
    if a.trace:
        writeTrace(tracePath, comp.traces)

    view = None
    if insideYade():
        from yadefiber import yadeview
        view = yadeview
        view.mirror(net)
    progress = Progress(len(plan), a.quiet)
    if not a.quiet:
        for p in stale:
            print("removed %s (left by an interrupted write)" % p)
        if LOCK.stalePid:
            print("took over the lock of %s from PID %d, which is no longer running" % (a.out, LOCK.stalePid))
        print("yade-fiber %s: alpha=%d N_F=%d nodes=%d rho %g -> %g (%d increments), relax=%s tol=%g steps=%d, "
              "threads=%d%s%s" % (yadefiber.__version__, a.alpha, a.fibers, net.numNodes, a.rho0, a.rho1, len(plan),
                                  a.relax, a.tol, a.steps, yadefiber.numThreads(),
                                  (", resumed at increment %d" % (len(rows) + 1)) + (
                                      ", step %d" % comp.partial["steps"] if comp.partial else "") if a.resume else "",
                                  ", extended to rho1 = %g" % extended if extended is not None else ""), flush=True)
        progress.header()

    def onIncrement(row):
        writeCsv(csvPath, comp.rows)
        if a.trace:
            writeTrace(tracePath, comp.traces)
        progress(row, comp.wallTotal)
        if view:
            view.mirror(net)

    comp.onIncrement = onIncrement

    def crossLinkHere():
        """--crosslink-at: bond the contacts of the relaxed state of the first loading increment at
        or beyond that density, once (its row records the number made, 'crosslinks_made', also when
        there were no contacts to bond), and checkpoint at once. Called after every increment and
        before the first one of a resumed run: a run killed between the increment's checkpoint
        and this one bonds the same state on resume."""
        if a.crosslinkAt is None or not comp.rows or any("crosslinks_made" in r for r in comp.rows):
            return
        last = comp.rows[-1]
        if last.get("phase", "load") != "load" or last["density"] < a.crosslinkAt:
            return
        made = net.crossLink(fraction=a.crosslinkFraction, KX=a.KX, seed=a.seed % 2 ** 63,
                             effectiveDiameter=a.effectiveDiameter * net.D)
        last["crosslinks_made"] = made
        C.saveCheckpoint(ckpt, net, comp)
        if not a.quiet:
            print("cross-linked %d of the contacts at rho = %.5f (increment %d, fraction %g, KX = %g)"
                  % (made, last["density"], last["increment"], a.crosslinkFraction, a.KX), flush=True)

    def increments():
        """Every increment still to do: the strain schedule, then stress control (which picks up
        its own state from the checkpoint); cross-links made where asked (crossLinkHere)."""
        crossLinkHere()
        for rho, phase in plan[len(comp.rows):]:
            row = comp.step(rho, phase)
            crossLinkHere()
            yield row
        if a.stressList:
            for row in comp.compressToStress(a.stressList, increment=a.increment, rhoMin=a.rho0):
                crossLinkHere()
                yield row

    def finish():
        summary = writeSummary(summaryPath, a, comp, True)
        if a.plot and comp.rows:
            C.plotCompression(pngPath, comp.rows, summary)
        if not a.quiet:
            tr = summary["transition"]
            for k in [k for k in tr if k != "primary"]:
                v = tr[k]
                print("transition (%s criterion): %s" % (k, "rho_c = %.5f, alpha rho_c = %.3f, caging number %.3f"
                                                         % (v["packing_density"], v["packing_density"] * summary["alpha"],
                                                            v["caging_number"]) if v else "no transition in range"))
            print("wrote %s, %s%s; total %.1f s" % (csvPath, summaryPath,
                                                    ", compress.png" if a.plot else "", comp.wallTotal), flush=True)
        return summary

    def stopped(e):
        # the run cannot go on (unstable model, unreachable stress target): say so in the summary
        try:
            writeSummary(summaryPath, a, comp, False, stopped="%s: %s" % (type(e).__name__, e))
        except OSError:
            pass

    if guiMode():
        # let YADE's loop drive one increment per iteration so the 3D view shows every increment
        from yade import O, PyRunner
        it = increments()

        def stepOne():
            try:
                next(it)
            except StopIteration:
                finish()
                LOCK.release()
                O.pause()
            except (C.StressControlError, yadefiber.InstabilityError, OSError) as e:
                stopped(e)
                sys.stderr.write("compress.py: error: %s\n" % message(e))
                LOCK.release()
                O.pause()
        view._compressStep = stepOne
        O.engines = [PyRunner(command="from yadefiber import yadeview; yadeview._compressStep()", iterPeriod=1)]
        try:
            from yade import qt
            qt.View()
        except Exception:
            pass
        O.run()
        return None
    try:
        for _ in increments():
            pass
    except (C.StressControlError, yadefiber.InstabilityError) as e:
        stopped(e)
        raise
    return finish()


def message(e):
    """The one line that reports the exception e to the user."""
    if isinstance(e, OSError) and not isinstance(e, OutputError):
        if e.filename is not None:
            return "cannot write %s: %s" % (e.filename, e.strerror or e)
        return "%s: %s" % (type(e).__name__, e)
    if isinstance(e, C.StressControlError):
        return "stress control: %s" % e
    if isinstance(e, yadefiber.InstabilityError):
        return "numerical instability: %s" % e
    if isinstance(e, MemoryError):
        return "out of memory (%s); use fewer fibers or a smaller alpha" % (e or "MemoryError")
    return str(e)


def run(argv):
    """main(argv) with the job's error handling: any expected failure is one line on stderr and
    exit status 2 (1 for an unexpected exception, with its traceback when YADEFIBER_TRACEBACK
    is set); returns the exit status."""
    try:
        main(argv)
        if guiMode():
            return None
        return 0
    except (ValueError, OSError, C.StressControlError, C.DirectoryLocked, yadefiber.InstabilityError,
            MemoryError) as e:
        sys.stderr.write("compress.py: error: %s\n" % message(e))
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("compress.py: interrupted; continue with --resume DIR\n")
        return 130
    except Exception as e:
        if os.environ.get("YADEFIBER_TRACEBACK"):
            raise
        sys.stderr.write("compress.py: error: unexpected %s: %s (set YADEFIBER_TRACEBACK=1 for a traceback)\n"
                         % (type(e).__name__, e))
        return 1
    finally:
        if LOCK is not None and not guiMode():
            LOCK.release()


if __name__ == "__main__" or insideYade():
    status = run(sys.argv[1:])
    if status is not None:
        sys.stdout.flush()
        sys.stderr.flush()
        if status != 0 or insideYade():
            os._exit(status)
