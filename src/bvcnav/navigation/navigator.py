"""Navigation layer: which point each robot aims at this step.

Independent of the controller (geometric, MPC, ...): it only chooses target
points, never touches cells or buffers. Every BVC controller moves a robot to
a point of its own buffered Voronoi cell whatever the target, so Lemma 1 /
Theorem 1 of Zhou et al. (2017) guarantee safety whatever this layer decides.
Deadlock resolution therefore only ever *moves targets*; it never shrinks or
skews the buffer (that would void Lemma 1).

Notation: ``p_i`` position, ``g_i`` goal, ``n_i`` nominal target (centre of
the center region in phase 1, else ``g_i``), ``d_i = ||n_i - p_i||``,
``u_i = (n_i - p_i) / d_i`` the nominal heading, ``v = max_speed``,
``dt`` the step, ``r_s`` the safety radius, ``R(a)`` the rotation by ``a``.

Navigation
----------
* **Two-phase navigation** (Guo & Zuo, sections II-A and II-D): with a center region ``C``, a
  robot targets ``C``'s centre until ``||p - c|| <= r_center``, then its goal
  (sticky; robots starting inside C go straight to their goals).
* **Routes**: with ``workspace.regions`` or ``obstacles`` the
  nominal target is the robot's current waypoint from a
  :class:`bvcnav.navigation.routing.Router` (through region overlaps, around obstacles);
  the router advances in :meth:`Navigator.update` and its ``region`` is the
  robot's base polygon. Progress restarts at each new waypoint.

Detection (per robot, per step; robots within ``goal_tolerance`` of their goal
are never flagged)
----------
* **Stalled**: the robot moved less than ``stall_speed_fraction * v * dt`` in
  a step. After ``stall_steps`` consecutive stalled steps it is *stuck*.
* **No progress (livelock)**: its best distance to ``n_i`` has not improved by
  ``progress_tolerance`` for ``progress_window`` steps. A robot oscillating
  back and forth (moving, so never "stalled") is caught by this rule.
* ``flagged = stuck | no_progress``. ``deadlock_events`` counts the
  transitions not-flagged -> flagged, ``robots_ever_stuck`` the robots
  flagged at least once. At the end of a run an unfinished robot that is
  flagged is ``deadlock``, any other unfinished robot ``timeout``.

Resolution (applied when a robot becomes flagged and has no detour running;
each part can be turned off in :class:`DeadlockOptions`)
----------
* **Right-hand rule** (``right_hand``; Zhou III-D, Zhu & Alonso-Mora): for
  ``detour_steps`` steps the target becomes ``p_i + R(-a) (n_i - p_i)``
  (rotated clockwise by ``a = detour_angle_deg``), recomputed every step.
  Everyone turns the same way, so two robots blocking each other slide past
  each other's right side and a symmetric ring starts to circulate.
  *Escalation*: the k-th consecutive attempt without progress lasts
  ``detour_steps * min(k, max_escalation)`` steps, and after
  ``flip_after`` failed attempts the side alternates (a wall or a parked
  cluster on the right would otherwise block the detour forever).
* **Vertex rule** (``vertex_rule``; Zhou III-D): a stuck robot sitting at a
  vertex of its cell (within ``vertex_tolerance``) aims along the adjacent
  cell edge on its detour side (clockwise along the CCW boundary = right):
  the target is ``p_i + d_i e`` with ``e`` the unit edge direction, held for
  the detour. The cell is recomputed from the positions
  (:func:`bvcnav.compute_cells`) only in steps where a detour starts.
* **Yielding by priority** (``yield_parked``, ``priority``): when robot ``i``
  is flagged, neighbours ``j`` ahead of it (``(p_j - p_i).u_i > 0``,
  ``||p_j - p_i|| <= yield_radius``, lateral offset ``< yield_radius``) of
  lower priority step aside: for ``yield_steps`` steps their target is the
  temporary waypoint ``p_j + yield_distance * s * perp(u_i)``, ``s`` the side
  of ``i``'s path ``j`` is on (exactly on the path: ``i``'s left, since ``i``
  detours right). Robots parked at their goal have the lowest priority
  (``yield_parked``); with ``priority`` moving robots are ranked by
  remaining distance to the goal (farther goes first), ties broken by
  index (a deterministic symmetry breaker).

Preventive rules (targets only, the same rule for every robot; :mod:`.flow`)
----------
* **Predictive right offset** (``right_offset``): the target turns clockwise
  by the smallest angle whose straight-line prediction is conflict-free
  within ``offset_horizon_steps`` (and, with ``offset_until_target``, before
  the robot reaches its target).
* **Roundabout paths** (``via_offset`` + ``roundabout``): where straight-line
  motion would bring ``K >= roundabout_min_crowd`` robots together, a robot
  follows the shortest path round a disc about that crowd point (radius
  ``K (2 r_s + roundabout_gap_steps v dt) / (2 pi)``) counter-clockwise, its
  target ``via_carrot_steps`` along the path ahead of its progress; robots
  whose disc would not fit the workspace aim at a right-offset via point.
* **Make way** (``make_way``; :mod:`.yielding`): a robot parked at its goal
  within ``2 r_s + make_way_clearance_steps v dt`` of a mover's predicted
  straight motion (``make_way_horizon_steps`` ahead) moves across that line
  to the strip's edge, and returns once the mover is past; with
  ``offset_ignores_parked`` the right offset does not turn for parked robots.

Everything is vectorised over robots; the only Python loops run over the few
robots that start a detour in a step.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..geometry.hashgrid import NeighbourLists
from ..geometry.vectors import distances
from ..scenarios.model import Scenario
from .bookkeeping import (
    arrival_pass,
    compact_rows,
    flag_pass,
    offset_inputs,
    offset_rotate,
    progress_pass,
    stall_pass,
    target_flags,
    update_core_pass,
)
from .flow import right_offset_angles_until, right_offset_velocities
from .yield_kernels import blockers_yield
from .yielding import make_way_in_free_space, make_way_inputs, make_way_stall_pass, make_way_targets

__all__ = ["DeadlockOptions", "Navigator", "HOLD_RULES"]

#: Rules that hold a robot on purpose (:meth:`Navigator.holds`; ``""`` when none does).
HOLD_RULES = ("passage", "packing", "order", "junction", "make_way", "detour", "yield")


@dataclass(frozen=True)
class DeadlockOptions:
    """Deadlock detection and resolution settings.

    Attributes
    ----------
    right_hand : bool
        Enable the right-hand-rule detour.
    vertex_rule : bool
        A stuck robot at a vertex of its cell aims along the adjacent edge.
    yield_parked : bool
        Robots parked at their goal step aside for a flagged robot they block.
    priority : bool
        Moving robots of lower priority (closer to their goal, then higher
        index) step aside for a flagged robot they block.
    stall_speed_fraction : float
        A step shorter than this fraction of ``max_speed * dt`` is a stall.
    stall_steps : int
        Consecutive stalled steps before a robot is flagged stuck.
    detour_steps : int
        Steps a flagged robot keeps its detour target (first attempt).
    detour_angle_deg : float
        Clockwise rotation of the target direction during a detour, degrees.
    max_escalation : int
        The k-th consecutive failed attempt lasts ``detour_steps *
        min(k, max_escalation)`` steps (1 disables escalation).
    flip_after : int
        Failed attempts on one side before the detour side alternates
        (0: always right).
    right_offset : bool
        Predictive right offset (:mod:`bvcnav.navigation.flow`): a robot that
        predicts a conflict within ``offset_horizon_steps`` turns its target
        clockwise by the smallest of ``offset_angles`` steps up to
        ``offset_max_deg`` that avoids it.
    vertex_tolerance_rs : float, units of r_s
        A robot this close to a vertex of its cell is "at the vertex".
    yield_radius_rs : float, units of r_s
        Neighbours within this distance ahead of a flagged robot may yield.
    yield_distance_rs : float, units of r_s
        Sideways length of a yield waypoint.
    yield_steps : int
        Steps a yielding robot keeps its waypoint.
    progress_window : int
        Steps without progress after which a robot counts as deadlocked.
    progress_tolerance_steps : float, units of max_speed * dt
        Improvement of the best distance to the nominal target that counts as
        progress.
    offset_clearance_rs : float, units of r_s
        Two robots predicted closer than this are in conflict (> 2).
    offset_horizon_steps : float, steps
        Look-ahead of the conflict prediction.
    offset_max_deg : float, degrees
        Largest clockwise offset of a target.
    offset_angles : int
        Candidate offsets ``offset_max_deg * k / offset_angles``, k = 0..offset_angles.
    offset_neighbours : int
        Nearest neighbours each robot checks for conflicts.
    via_offset : bool
        Robots whose straight-line motion would meet ``via_min_crowd`` or
        more robots within ``via_clearance_rs`` at once first aim at a via
        point offset to the right (:func:`bvcnav.navigation.flow.via_points`);
        open plane or convex workspace without a center region only.
    via_gap_steps : float, units of max_speed * dt
        Crowd clearance ``2 r_s + via_gap_steps * max_speed * dt``: a robot
        following another at distance ``d`` inside its cell advances at most
        ``(d - 2 r_s) / 2`` per step, so full speed in a stream needs a gap of
        two steps.
    via_min_crowd : int
    via_carrot_steps : float, units of max_speed * dt
        A robot heading for its via point aims at most this far ahead.
    packing : bool
        Dense goal packings spread out, then contract on one shared scale
        (:mod:`bvcnav.navigation.packing`); open plane or convex workspace
        without routes or a center region only.
    pack_gap_rs : float, units of r_s
        Goals closer than this belong to one packing (a robot cannot pass
        between two robots parked closer than ``4 r_s``).
    pack_spread_rs : float, units of r_s
        Smallest goal distance of the spread copy of a packing.
    pack_min_robots : int
        Smaller groups of close goals are no packing.
    pack_tolerance_steps : float, units of max_speed * dt
        The shared scale drops only when every member is this close to its target.
    passage_rule : bool
        One-lane passages between obstacles get a direction token
        (:mod:`bvcnav.navigation.passages`): robots of one direction at a
        time cross, the others park beside the mouth.
    passage_width_rs : float, units of r_s
        A gap between two obstacles is one lane when its width minus
        ``2 r_s`` (where centres may be) is below this (two robots side by
        side need ``2 r_s`` between centres plus room to pass).
    passage_two_way_rs : float, units of r_s
        Gaps whose eroded width is at least this (3: free width 5 r_s, where
        corridor regions get keep-right lanes, ``lane_min_width_rs``; at 4.85 r_s
        two-way was slower on the oncoming corridor) (and below
        ``passage_width_rs``) are two-way unless a goal lies in them or
        within ``passage_exit_rs`` of a mouth (an aisle robots park in), they
        come within the one-lane bound ``L = (2 + passage_width_rs) r_s`` of a
        narrower one-lane passage, or they are a lone door less than ``2 L``
        deep (:func:`bvcnav.navigation.passage_shapes.two_way_gaps`); at or
        above ``passage_width_rs``: off.
    passage_approach_rs : float, units of r_s
        Robots request a passage this far (plus two steps) from its mouth.
    passage_park_rs : float, units of r_s
        Waiting robots park this far back from the mouth and beside it.
    passage_exit_rs : float, units of r_s
        An admitted robot frees the passage this far (plus one step) beyond the far mouth.
    roundabout : bool
        Robots with a via point instead follow the shortest path round the
        crowd point keeping a disc on their left (tangent, counter-clockwise
        arc, tangent; :func:`bvcnav.navigation.flow.roundabout_paths`), their
        target ``via_carrot_steps`` ahead of their progress along it. Robots
        whose disc does not fit the workspace ``r_s`` clear of its walls keep
        the via point.
    roundabout_gap_steps : float, units of max_speed * dt
        The disc of a crowd of ``K`` is the circle on which ``K`` robots are
        ``2 r_s + roundabout_gap_steps * max_speed * dt`` apart: two steps let
        a robot on the arc move at full speed towards the one ahead inside its
        cell.
    roundabout_max_fraction : float in (0, 1)
        The disc radius is at most this fraction of the distance from the
        crowd point to the start and to the goal.
    roundabout_min_crowd : int
        Smaller predicted crowds (``K``) keep the via point.
    offset_until_target : bool
        The right offset's look-ahead ends when the robot reaches its target
        (the center region's rim in phase 1): conflicts predicted past it,
        where the robot stops or turns to its goal, are not avoided.
    route_congestion : float
        Congestion-aware routing (:mod:`bvcnav.navigation.congestion`): extra
        route cost per unit length for each robot per lane already planned
        through the same place with a conflicting heading (0: shortest paths).
    route_cell_rs : float, units of r_s
        Side of the load grid of the congestion cost.
    route_same_direction : float
        Share of the congestion cost charged for traffic going the same way (in [0, 1]).
    route_passes : int
        Assignment passes (the first loads robots one by one, later ones re-plan each).
    route_lane_rs : float, units of r_s
        Keep-right lanes (:mod:`bvcnav.navigation.lanes`): interior route
        waypoints move this far to the right of the direction of travel where
        the legs stay clear (0: off).
    make_way : bool
        Parked robots step off the predicted paths of unfinished robots
        before anyone stalls (:mod:`bvcnav.navigation.yielding`): a robot
        parked within ``2 r_s + make_way_clearance_steps * max_speed * dt``
        of a mover's straight motion towards its target (the next
        ``make_way_horizon_steps`` steps) moves across that line to the strip's
        edge, and returns to its goal once the mover is past.
    make_way_clearance_steps : float, units of max_speed * dt
        Strip half width beyond ``2 r_s``.
    make_way_horizon_steps : float, units of max_speed * dt
        Length of each mover's predicted motion.
    make_way_walls : bool
        Make-way points past a wall move back into the free space, or across
        the mover's line if that leaves it no room, or are dropped
        (:func:`~bvcnav.navigation.yielding.make_way_in_free_space`). Off by
        default: it helps mpc and ilqr in closed corridors but costs the
        liveness suite's two-lane hallway 57 -> 62 steps (docs/corridors_closed.md).
    arrival_order : bool
        A robot whose goal lies in the lane of a deeper robot of its direction
        does not park yet: it waits in a staggered queue short of its goal until
        the deeper one has passed (:mod:`bvcnav.navigation.arrival_order`; held
        robots report ``order`` in :meth:`Navigator.holds`). Off by default
        (docs/corridors_closed.md, "Arrival order").
    arrival_order_hold_rs : float, units of r_s
        Distance of the queue's first place short of the goal.
    arrival_order_patience : float, units of (hold + 2 r_s + v dt) / (v dt)
        Most steps a robot waits in the queue in all (cycles release).
    arrival_order_reach_rs : float, units of r_s
        Robots farther than this from a goal do not hold it up.
    arrival_order_gap_rs : float, units of r_s
        Places in the queue keep ``gap r_s + v dt`` apart and from parked robots.
    arrival_order_queue_rs : float, units of r_s
        How far the queue reaches past its first place.
    offset_ignores_parked : bool
        The predictive right offset does not count robots parked at their
        goals (or making way) as conflicts: those in the way make way, the
        others are passed without turning.
    junction_roundabout : bool
        Routes through a junction (a roadmap node passed by
        ``junction_min_routes`` routes, legs of three or more directions)
        go round it counter-clockwise on a disc of ``junction_radius_rs``
        (:mod:`bvcnav.navigation.junctions`).
    junction_radius_rs : float, units of r_s
        Radius of the junction roundabout (> 0).
    junction_min_routes : int
        Routes through a node that make it a junction.
    corridor_lanes : bool
        Robots travelling along a corridor region (a convex region at least
        ``lane_min_width_rs`` wide and ``lane_min_aspect`` times as long) aim at
        a carrot in the middle of its right half (:mod:`bvcnav.navigation.corridor_lanes`).
    lane_min_width_rs : float, units of r_s
        Narrowest corridor with two lanes (> 0).
    lane_max_width_rs : float, units of r_s
        Widest corridor (wider regions are rooms; > 0).
    lane_min_aspect : float
        Length / width of a corridor region (> 0).
    lane_look_steps : float, units of max_speed * dt
        How far ahead along the corridor's axis the lane carrot is (> 0).
    lane_exit_rs : float, units of r_s
        A robot leaves its lane this far (along the axis) before its target (>= 0).
    lane_follow : bool
        Car following in a lane: a robot's lane carrot stays ``2 r_s + 2
        lane_gap_steps`` steps behind the next robot ahead in its lane (robots
        side by side zip into one file).
    lane_gap_steps : float, units of max_speed * dt
        Half the gap kept beyond ``2 r_s`` between robots of one lane (>= 0).
    lane_junction_rs : float, units of r_s
        Lane followers this close to the overlap of two crossing corridors claim
        it; one corridor (both directions, in their lanes) crosses at a time,
        the others stop at the line (0: no junction token).
    lane_junction_hold : int
        Steps a corridor keeps a junction while another waits before its robots
        outside stop too (0: while it has claimants). 15 by default: both axes of
        a busy cross flow (40 robots at a 3 m cross, geometric 68 -> 52 s; a 1.6 m
        cross no longer gridlocks for geometric and mpc), at 5 % on a lone
        4-arm cross of 16 (the liveness suite's ``crossing``: 109 -> 114 steps);
        docs/junctions.md.
    lane_junction_clear_rs : float, units of r_s
        A robot frees the junction this far before it is ``r_s`` past the far edge (>= 0).
    passage_queue : bool
        A single-file queue at each one-lane passage mouth (:mod:`.passages`): waiting robots park in
        a line along the approach, beside the exit strip; the head of the queue is admitted first and
        aims at a staging point on the passage axis before its route, one robot leaving the file at
        a time. Used in scenes without workspace walls (regions, or obstacles in the open plane);
        with walls the parking slots beside the mouth are kept (a queue beside a gap between an
        obstacle and a wall squeezed the admitted robot against the obstacle corner). An admitted
        robot whose staging point is hidden from it follows its route until the point is in sight.
    passage_stage_rs : float, units of r_s
        How far before the mouth, on the axis, the staging point is (>= 0).
    passage_queue_gap_steps : float, units of max_speed * dt
        Gap beyond ``2 r_s`` between neighbouring queue slots (>= 0).
    passage_queue_side_rs : float, units of r_s
        Distance of the queue's file from the edge of the exit strip (``w / 2`` from the axis) (>= 0).
    passage_queue_batch : int
        Most robots admitted in one turn while the other side waits (0: every robot that queued
        before the other side's first waiter; first come, first served).
    passage_queue_sight : bool
        Queue files for crowded rooms (:mod:`.passage_queue`) at mouths whose approach has room for a
        file (:func:`.passage_queue.has_room`: at least one file's worth of slots in sight; a room, not
        a corridor): slots only in sight of the approach (none behind a wall), the first row
        ``4 r_s + max_speed dt`` behind the mouth (a lane along the wall face), the waiter nearest the
        staging point admitted first. Other mouths keep the plain file (Menge's maze: all but one of
        its 349). Empties rooms of 20-40 robots through one-lane exits that froze with the plain file
        everywhere: docs/passage_queues.md.
    passage_door_deck : bool
        Doors without queue files: the waiter nearest the mouth waits on deck, beside the exit strip
        at the mouth (:meth:`.passages.PassageRule._make_deck`), the next one in the hole right behind it,
        instead of in the first parking slots; admission goes to the waiter nearest the staging point.
    passage_goal_slots : bool
        Goals inside one-lane passages (:mod:`.goal_slots`): a robot whose route ends in a passage's lane
        requests it like one passing through; a non-admitted robot in the lane that does not use it
        occupies it; a robot parked in the lane with a mover behind it leaves on the mover's far side
        and comes back after it (grid maps: goals in one-cell slots).
    passage_goal_slot_width_rs : float, units of r_s
        Goal slots apply to one-lane passages whose free width (wall to wall) is below this plus one
        ``max_speed * dt``: two robots abreast need ``4 r_s``.
    passage_goal_slot_reach_rs : float, units of r_s
        A slot lane reaches this far beyond each mouth (1: measured on the grid-map suite, 2 solved one
        more scene there and lost two of the probe scenes).
    passage_lane_order : bool
        Several goals in one slot lane (:mod:`.aisle_order`, with ``passage_goal_slots``): a robot bound for a
        shallower goal waits for one bound deeper from the same mouth; a resident in the way of a deeper-goal
        robot waiting at a mouth leaves through that mouth and comes back after it (warehouse aisles).
    passage_route_order : bool
        A robot within the request boxes of several one-lane passages requests only the slot lane its route
        crosses first (:mod:`.aisle_route_order`; else one at a warehouse aisle's mouth may take the token of
        the cross-aisle gap beyond it and drive through the aisle without the aisle's). Off: measured on the
        grid-map suite it brought two more runs home but slowed others, and exempting robots already inside
        the aisle (needed by the two-robot aisle scene of ``tests/test_passage_one_request.py``) lost one of
        those runs again (docs/gridmaps.md).
    passage_bends : bool
        Bent one-lane corridors (L, U, zigzag legs chained at their bends, :mod:`.passage_bends`) get one
        direction token each, requested at their two mouths (:mod:`.passage_bend_rule`); their legs are no
        straight passages then (docs/passages_found.md).
    passage_file_admission : bool
        One-way traffic through a passage ``6 r_s`` wide is admitted as a whole file, not one robot at a
        time (:mod:`.passage_admission`), at every passage. Off (the default): only where the approach
        narrows to the mouth (a funnel, :func:`.passage_admission.narrow_approach`; 50 robots 70.8 -> 33.0 s);
        at a door in a flat wall (100 robots 79.4 -> 173.4 s with it on) two files abreast go one robot each.
    route_recover : bool
        A routed robot pushed out of sight of its waypoint (a follower slides along its neighbour's
        cell edge behind a door corner) aims at the previous waypoint again while it sees that one
        (:meth:`bvcnav.navigation.routing.Router.update`); not in scenes with one-lane passages, whose
        rule parks robots out of sight of their routes on purpose.
    route_carrot_steps : float, units of max_speed * dt
        A routed robot that sees its waypoint aims at most this far ahead on the
        segment to it (:meth:`bvcnav.navigation.routing.Router.carrot_targets`): the closest point
        of its cell to a far waypoint can lie far along the edge shared with a neighbour, off the
        route. Not in scenes with one-lane passages (their queues were slower with it). 0: off. Horizon
        controllers (mpc, ilqr) track a carrot at full speed from 1.6 steps on (their default input
        weight ``r = q dt^2``, docs/tracking.md).
    offset_penalty_steps : float, units of max_speed * dt
        ``w`` of the right offset's RVO penalty (van den Berg et al. 2008):
        each robot takes the candidate angle of least ``w / t + |s - R(-a) s|``
        (``t`` its first predicted conflict, steps; no term if none within the
        look-ahead; ``s`` its nominal step), so a far conflict no longer buys a
        large turn (0: the smallest conflict-free angle, else the latest
        conflict) (:mod:`bvcnav.navigation.flow`, "Crowds").
    offset_priority_steps : float, units of max_speed * dt
        A neighbour whose goal is more than this much closer than a robot's own
        gives way to it (it is no conflict of the robot's offset; the neighbour
        still sees the robot): robots with the farthest to go, which decide the
        makespan, keep their lines (``inf``: every neighbour is a conflict). Not
        in fleets of mixed speeds (distance to go is not time to go there).
    offset_reciprocal_steps : float, units of max_speed * dt
        With ``offset_penalty_steps > 0``: a moving neighbour whose goal is
        within this much of the robot's own distance is predicted to turn its
        nominal step by the same candidate angle (it applies the same rule), as
        reciprocal velocity obstacles do; a small shared turn then resolves a
        symmetric head-on conflict early (0: neighbours keep their last step).
    offset_hysteresis_steps : float, units of max_speed * dt
        With ``offset_penalty_steps > 0``: a robot keeps its previous offset
        angle unless another candidate's penalty is lower by more than this
        (no 0 / 60 degree toggling from one step to the next); 0: off.
    offset_behind_deg : float, degrees
        With ``offset_penalty_steps > 0``: a robot whose earliest predicted
        conflict is a neighbour crossing its line at more than this angle (and
        less than ``180 -`` it), which reaches the crossing first, turns to the
        side of that neighbour's velocity obstacle that passes behind it
        (counter-clockwise if it moves to the robot's right); the neighbour is
        a conflict whatever its priority. 0: off.
    offset_on_paths : bool
        Robots on roundabout paths take the right offset too, looking
        ``offset_horizon_steps`` ahead along their carrot; robots on a
        roundabout whose centre is within the via-point crowd clearance of
        theirs (one symmetric crowd, already spaced by the paths) are no
        conflict of each other's.
    offset_speeds : int
        With ``offset_penalty_steps > 0``: the right offset's RVO penalty also
        samples ``offset_speeds`` slower speeds, ``k / offset_speeds`` of the
        nominal step for ``k = offset_speeds - 1 .. 0`` (van den Berg et al.
        2008's sampled velocities; the target is then that fraction of one step
        ahead), so a robot that predicts a conflict at every heading can let the
        neighbour pass first (:mod:`bvcnav.navigation.flow`, "Speed candidates"). 0: off.
    offset_wait_steps : int
        With ``offset_speeds``: after this many consecutive slowed steps a robot
        takes a full-speed candidate for one step (bounded waiting: no robot waits
        for ever, and one below ``stall_speed_fraction`` is never flagged stalled
        by waiting alone while this is below ``stall_steps``).
    give_way : bool
        Routed robots in contact whose targets point at each other (:mod:`bvcnav.navigation.give_way`):
        side by side, the one with the shorter remaining route aims straight at the other (its cell
        holds it) while the other moves ahead; head on, both aim along their right normal unless
        that runs into an obstacle. Not in scenes with one-lane passages.
    give_way_gap_steps : float, units of max_speed * dt
        Contact: centre distance below ``2 r_s + give_way_gap_steps * max_speed * dt`` (>= 0).
    crossing_yield : bool
        Of two robots whose paths cross (``sin theta >= crossing_yield_sin``) and that would meet in
        the crossing zone, the one farther from it slows so that it reaches the zone no sooner than
        the other clears it (:mod:`bvcnav.navigation.crossing_yield`; first come, first served).
    crossing_yield_gap_steps : float, units of max_speed * dt
        Extra clearance of the crossing zone (>= 0).
    crossing_yield_reach_steps : float, units of max_speed * dt
        Only crossings this close along both paths count (> 0).
    crossing_yield_sin : float
        Smallest sine of the crossing angle (in (0, 1]); flatter crossings are give way's.
    fleet_carrot_steps : float, units of each robot's own step ``v_i dt``
        In a mixed fleet (radii, weights or speeds differ) in the open plane or a convex workspace
        without a center region (``mixed_circle(40)``: 537 -> 576 steps with it), a
        robot heading for its nominal target aims at most this many of its own steps ahead on the
        segment to it (:func:`bvcnav.navigation.fleet.own_carrot_targets`): the closest point of a
        large slow robot's wide cell to a goal tens of metres away lies on a far vertex of the edge
        shared with a robot metres ahead, and it slid along that edge at full speed, 1.2x its
        straight line. 0: off. Uniform fleets are unchanged (measured: mixed results there).
    route_sight_rs : float, units of r_s
        A routed robot skips ahead to a waypoint on sight only when the segment misses the obstacles
        grown by ``margin + min(route_sight_rs r_s, clearance / 2)`` (0: the margin only).
    route_reroute_steps : int
        A routed robot that has seen neither its waypoint nor the one before for this many steps in
        a row (pushed into a concave pocket of an obstacle: the corner between a wall and its fin)
        gets a new shortest route from where it stands (:mod:`bvcnav.navigation.reroute`); with
        ``route_recover`` only (going back a leg is the first remedy for lost sight). 0: off.
    route_detour_bound : bool
        Congestion-aware routes longer (in free-flow time) than the longest shortest route are
        replaced by the shortest (:class:`bvcnav.navigation.routing.Router`); off by default.
    route_slowest_bound : bool
        A congestion-aware route that would be the slowest of all (its free-flow time above every
        other robot's) is re-planned with the congestion weight halved until it is not, down to the
        shortest route (:func:`bvcnav.navigation.congestion.assign_routes`).
    head_on_stall_steps : int
        Two robots in contact, each pressing on the other with opposing headings, both stalled for
        this many steps, are flagged stuck at once and both start the right-hand detour
        (:mod:`bvcnav.navigation.head_on`; 0: off, they wait for ``stall_steps``).
    head_on_gap_steps : float, units of max_speed * dt
        Contact for the head-on rule and the detour release: centre distance below
        ``2 r_s + head_on_gap_steps * max_speed * dt`` (>= 0).
    detour_release : bool
        A right-hand detour ends as soon as the robot presses on no robot in contact (its line
        ahead is open) instead of after its ``detour_steps`` (:mod:`bvcnav.navigation.head_on`).
    roundabout_max_slowdown : float, fraction of the path's full-speed time
        A robot drops its roundabout path (and keeps its via point) when the disc, capped inside
        the starts and goals, packs its crowd so closely that the ring, circulating at
        ``(d - 2 r_bar) / (2 max_speed dt)`` of full speed at spacing ``d``, lengthens its trip by
        more than this share (:mod:`bvcnav.navigation.ring_fit`; ``r_bar`` the fleet's mean
        radius). Packing members keep their paths. ``inf``: off.
    roundabout_lanes : int
        Most concentric lanes of a roundabout whose one ring would be too slow (above): its
        crowd alternates between lanes one full-speed ring spacing apart, in the order of the
        starts round the crowd point (:func:`bvcnav.navigation.ring_fit.fit_rings`); robots
        still too slow keep their via points. 1: no lanes.
    roundabout_mean_radius : bool
        Space roundabout rings in the fleet's mean radius, ``2 r_bar + roundabout_gap_steps *
        max_speed * dt``, instead of ``r_s``, the smallest radius (same in a uniform fleet).
        Measured: ``menge_circle(60)`` 21.2 -> 17.3 s, but ``mixed(60)`` (mixed speeds too)
        slower on 5 of 8 seeds (74.4 -> 78.0 s at most); off by default.
    open_carrot_steps : float, units of max_speed * dt
        Uniform fleets in the open plane or a convex workspace, without routes or a center region: a
        robot heading for its (possibly offset) target whose straight step conflicts with no
        neighbour (``open_carrot_gap_steps``, ``open_carrot_horizon_steps``) aims at most this far
        ahead on the line to it (:mod:`bvcnav.navigation.open_carrot`),
        not at the closest point of its cell to a goal metres away, which lies far along a
        neighbour's edge (a slide 30-50 degrees off its line). 0: off (measured in
        docs/liveness_square.md: sparse crowds gain, dense ones vary both ways).
    open_carrot_gap_steps : float, units of max_speed * dt
        Conflict distance of the open carrot's test: ``2 r_s + open_carrot_gap_steps * max_speed * dt`` (>= 0).
    open_carrot_horizon_steps : float, steps
        The open carrot is taken only when the straight step meets no neighbour (moving on at its last
        step) within this many steps; otherwise the robot keeps its far target and slides along the
        edge, the turn that avoids the neighbour (>= 0).
    open_carrot_head_on_steps : int
        Where the open carrot is on, the head-on rules (:mod:`bvcnav.navigation.head_on`) are too:
        two robots in contact pressing on each other head on are flagged after this many stalled
        steps, and a detour ends once the way ahead is open (``head_on_stall_steps`` and
        ``detour_release`` in that scope only; robots keep their lines until contact, so contacts are
        resolved by the rule instead of an early slide). 0: only the global head-on settings.
    open_carrot_parked_steps : float, steps
        Robots parked at their goals do not step aside by themselves (make way moves them only
        as the mover comes): the open carrot is not taken while the straight motion meets a parked
        robot within this many steps, so the robot slides along its edge early and reaches the gap
        make way opens (>= 0; 0: parked robots count as any other).
    open_carrot_release_attempts : int
        A right-hand detour ends once the way ahead is open (``detour_release``, the open carrot's
        head-on rules) only on a robot's first this many attempts without progress in between;
        later attempts run their escalated ``detour_steps`` (in a jam of three or more the released
        detours otherwise restart every few steps and never get anyone out). 0: always released.
    """

    right_hand: bool = True
    right_offset: bool = True
    via_offset: bool = True
    vertex_rule: bool = False
    yield_parked: bool = True
    priority: bool = False
    resolve_livelock: bool = False
    stall_speed_fraction: float = 0.1
    stall_steps: int = 10
    detour_steps: int = 10
    detour_angle_deg: float = 90.0
    max_escalation: int = 4
    flip_after: int = 2
    vertex_tolerance_rs: float = 0.005
    yield_radius_rs: float = 5.0
    yield_distance_rs: float = 4.0
    yield_steps: int = 15
    progress_window: int = 50
    progress_tolerance_steps: float = 0.005
    offset_clearance_rs: float = 3.0
    offset_horizon_steps: float = 20.0
    offset_max_deg: float = 60.0
    offset_angles: int = 4
    offset_neighbours: int = 8
    via_gap_steps: float = 2.5
    via_carrot_steps: float = 2.0
    via_min_crowd: int = 4
    packing: bool = True
    pack_gap_rs: float = 3.0
    pack_spread_rs: float = 6.0
    pack_min_robots: int = 4
    pack_tolerance_steps: float = 0.05
    passage_rule: bool = True
    passage_width_rs: float = 4.0
    passage_two_way_rs: float = 3.0
    passage_approach_rs: float = 8.0
    passage_park_rs: float = 3.0
    passage_exit_rs: float = 2.0
    # Roundabout paths around predicted crowds (symmetric crowds, flow.roundabout_paths).
    roundabout: bool = True
    roundabout_gap_steps: float = 2.0
    roundabout_max_fraction: float = 0.9
    offset_until_target: bool = True
    roundabout_min_crowd: int = 4
    route_congestion: float = 8.0
    route_cell_rs: float = 5.0
    route_same_direction: float = 0.2
    route_passes: int = 2
    route_lane_rs: float = 0.0
    # Make way: parked robots leave the predicted paths of movers (navigation/yielding.py).
    make_way: bool = True
    make_way_clearance_steps: float = 1.0
    make_way_horizon_steps: float = 10.0
    make_way_walls: bool = False
    # Arrival order: goals on a deeper follower's lane park last (navigation/arrival_order.py).
    arrival_order: bool = False
    arrival_order_hold_rs: float = 2.0
    arrival_order_patience: float = 30.0
    arrival_order_reach_rs: float = 40.0
    arrival_order_gap_rs: float = 4.0
    arrival_order_queue_rs: float = 20.0
    offset_ignores_parked: bool = True
    # Roundabouts at route junctions (navigation.junctions).
    junction_roundabout: bool = False
    junction_radius_rs: float = 3.0
    junction_min_routes: int = 2
    # Keep-right lanes in corridor regions (navigation.corridor_lanes).
    corridor_lanes: bool = True
    lane_min_width_rs: float = 5.0
    lane_max_width_rs: float = 12.0
    lane_min_aspect: float = 2.0
    lane_look_steps: float = 5.0
    lane_exit_rs: float = 4.0
    lane_follow: bool = True
    lane_gap_steps: float = 0.5
    lane_junction_rs: float = 10.0
    lane_junction_hold: int = 15
    lane_junction_clear_rs: float = 3.0
    # Single-file queues at one-lane passage mouths (navigation.passages, queue mode).
    passage_queue: bool = True
    passage_stage_rs: float = 1.5
    passage_queue_gap_steps: float = 1.0
    passage_queue_side_rs: float = 1.0
    passage_queue_batch: int = 0
    passage_queue_sight: bool = True
    passage_door_deck: bool = True
    passage_goal_slots: bool = True
    passage_goal_slot_width_rs: float = 4.0
    passage_goal_slot_reach_rs: float = 1.0
    passage_lane_order: bool = True
    passage_route_order: bool = False
    passage_bends: bool = True
    passage_file_admission: bool = False
    # Routed robots pushed out of sight of their waypoint go back a leg; carrots (navigation.routing).
    route_recover: bool = True
    route_carrot_steps: float = 3.0
    # Dense crowds: the right offset weighs a conflict against the turn (flow, RVO penalty).
    offset_penalty_steps: float = 2.0
    offset_priority_steps: float = 10.0
    offset_reciprocal_steps: float = 0.5
    # The right offset: hysteresis, crossing neighbours passed behind, roundabout followers (flow).
    offset_hysteresis_steps: float = 0.0
    offset_behind_deg: float = 0.0
    offset_on_paths: bool = False
    # The right offset: speed candidates in the RVO penalty, waiting bounded (flow, "Speed candidates").
    offset_speeds: int = 0
    offset_wait_steps: int = 6
    # Routed robots in contact whose targets cross: one gives way side by side, both keep right head on.
    give_way: bool = True
    give_way_gap_steps: float = 0.5
    # Crossing paths: the later robot slows to pass behind the earlier one (navigation.crossing_yield).
    crossing_yield: bool = False
    crossing_yield_gap_steps: float = 1.0
    crossing_yield_reach_steps: float = 20.0
    crossing_yield_sin: float = 0.5
    # Mixed fleets in the open plane: a carrot a few of each robot's own steps ahead (navigation.fleet).
    fleet_carrot_steps: float = 10.0
    route_sight_rs: float = 0.5
    route_reroute_steps: int = 5
    route_detour_bound: bool = False
    route_slowest_bound: bool = True
    # Head-on stalls: flagged after head_on_stall_steps; detours end once the way ahead is open (head_on.py).
    head_on_stall_steps: int = 0
    head_on_gap_steps: float = 0.5
    detour_release: bool = False
    # Roundabout rings that fit (ring_fit.py).
    roundabout_max_slowdown: float = 1.0
    roundabout_mean_radius: bool = False
    roundabout_lanes: int = 2
    # Open crowds: robots whose straight step is free aim a few steps ahead, not at the far goal (open_carrot.py).
    open_carrot_steps: float = 2.0
    open_carrot_gap_steps: float = 2.0
    open_carrot_horizon_steps: float = 0.0
    open_carrot_head_on_steps: int = 2
    open_carrot_parked_steps: float = 10.0
    open_carrot_release_attempts: int = 1

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "bool" and not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"deadlock.{f.name}: expected true or false, got {v!r}")
            if f.type == "int" and not _integer(v):
                raise ValueError(f"deadlock.{f.name}: expected an integer, got {v!r}")
            if f.type == "float" and not _number(v):  # NaN never; inf where a field allows it (below)
                raise ValueError(f"deadlock.{f.name}: expected a number, got {v!r}")
        if self.stall_steps < 1 or self.detour_steps < 0:
            raise ValueError("deadlock: stall_steps must be >= 1 and detour_steps >= 0")
        if not 0 < self.stall_speed_fraction < 1:
            raise ValueError(
                f"deadlock.stall_speed_fraction: expected a number in (0, 1), got {self.stall_speed_fraction}"
            )
        for name in (
            "max_escalation",
            "progress_window",
            "offset_angles",
            "offset_neighbours",
            "via_min_crowd",
            "pack_min_robots",
            "roundabout_min_crowd",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"deadlock.{name}: expected an integer >= 1, got {getattr(self, name)}")
        for name in (
            "flip_after",
            "yield_steps",
            "vertex_tolerance_rs",
            "yield_radius_rs",
            "yield_distance_rs",
            "progress_tolerance_steps",
            "offset_horizon_steps",
            "pack_tolerance_steps",
            "passage_width_rs",
            "passage_two_way_rs",
            "passage_approach_rs",
            "passage_park_rs",
            "passage_exit_rs",
            "passage_goal_slot_width_rs",
            "passage_goal_slot_reach_rs",
            "route_congestion",
            "route_lane_rs",
            "arrival_order_hold_rs",
            "arrival_order_patience",
            "arrival_order_reach_rs",
            "arrival_order_gap_rs",
            "arrival_order_queue_rs",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"deadlock.{name}: expected a number >= 0, got {getattr(self, name)}")
        if not self.offset_clearance_rs > 2:
            raise ValueError(f"deadlock.offset_clearance_rs: expected a number > 2, got {self.offset_clearance_rs}")
        if not self.pack_gap_rs > 2 or not self.pack_spread_rs > 2:
            raise ValueError(
                f"deadlock.pack_gap_rs, pack_spread_rs: expected numbers > 2, got {self.pack_gap_rs}, "
                f"{self.pack_spread_rs}"
            )
        if not self.roundabout_gap_steps > 0:
            raise ValueError(f"deadlock.roundabout_gap_steps: expected a number > 0, got {self.roundabout_gap_steps}")
        if not 0 < self.roundabout_max_fraction < 1:
            raise ValueError(
                f"deadlock.roundabout_max_fraction: expected a number in (0, 1), got {self.roundabout_max_fraction}"
            )
        if not self.route_cell_rs > 0 or not 0 <= self.route_same_direction <= 1 or self.route_passes < 1:
            raise ValueError(
                "deadlock.route_cell_rs, route_same_direction, route_passes: expected a number > 0, a number "
                f"in [0, 1] and an integer >= 1, got {self.route_cell_rs}, {self.route_same_direction}, "
                f"{self.route_passes}"
            )
        if not self.junction_radius_rs > 0 or self.junction_min_routes < 1:
            raise ValueError(
                "deadlock.junction_radius_rs, junction_min_routes: expected a number > 0 and an integer >= 1, "
                f"got {self.junction_radius_rs}, {self.junction_min_routes}"
            )
        if not self.via_gap_steps > 0:
            raise ValueError(f"deadlock.via_gap_steps: expected a number > 0, got {self.via_gap_steps}")
        if not 0 <= self.offset_max_deg <= 90:
            raise ValueError(f"deadlock.offset_max_deg: expected a number in [0, 90], got {self.offset_max_deg}")
        for name in (
            "make_way_clearance_steps",
            "make_way_horizon_steps",
            "lane_exit_rs",
            "lane_gap_steps",
            "lane_junction_rs",
            "lane_junction_clear_rs",
            "passage_stage_rs",
            "passage_queue_gap_steps",
            "passage_queue_side_rs",
            "offset_penalty_steps",
            "offset_reciprocal_steps",
            "offset_hysteresis_steps",
        ):
            _require(self, name, _finite_number, lambda v: v >= 0, "a finite number >= 0")
        _require(self, "offset_behind_deg", _finite_number, lambda v: 0 <= v < 90, "a number in [0, 90)")
        _require(self, "offset_priority_steps", _number, lambda v: v >= 0, "a number >= 0 (inf: off)")
        for name in ("lane_min_width_rs", "lane_max_width_rs", "lane_min_aspect", "lane_look_steps"):
            _require(self, name, _finite_number, lambda v: v > 0, "a finite number > 0")
        for name in ("lane_junction_hold", "passage_queue_batch"):
            _require(self, name, _integer, lambda v: v >= 0, "an integer >= 0")
        _require(self, "route_carrot_steps", _finite_number, lambda v: v >= 0, "a finite number >= 0")
        _require(self, "give_way_gap_steps", _finite_number, lambda v: v >= 0, "a finite number >= 0")
        _require(self, "crossing_yield_gap_steps", _finite_number, lambda v: v >= 0, "a finite number >= 0")
        _require(self, "crossing_yield_reach_steps", _finite_number, lambda v: v > 0, "a finite number > 0")
        _require(self, "crossing_yield_sin", _finite_number, lambda v: 0 < v <= 1, "a number in (0, 1]")
        _require(self, "fleet_carrot_steps", _finite_number, lambda v: v >= 0, "a finite number >= 0")
        _require(self, "route_sight_rs", _finite_number, lambda v: v >= 0, "a finite number >= 0")
        _require(self, "route_reroute_steps", _integer, lambda v: v >= 0, "an integer >= 0 (0: off)")
        _require(self, "head_on_stall_steps", _integer, lambda v: v >= 0, "an integer >= 0 (0: off)")
        _require(self, "offset_speeds", _integer, lambda v: 0 <= v <= 16, "an integer in [0, 16] (0: off)")
        _require(self, "offset_wait_steps", _integer, lambda v: v >= 1, "an integer >= 1")
        _require(self, "head_on_gap_steps", _finite_number, lambda v: v >= 0, "a finite number >= 0")
        _require(self, "roundabout_max_slowdown", _number, lambda v: v >= 0, "a number >= 0 (inf: off)")
        _require(self, "roundabout_lanes", _integer, lambda v: 1 <= v <= 8, "an integer in [1, 8]")
        _require(self, "open_carrot_steps", _finite_number, lambda v: v >= 0, "a finite number >= 0 (0: off)")
        _require(self, "open_carrot_gap_steps", _finite_number, lambda v: v >= 0, "a finite number >= 0")
        _require(self, "open_carrot_horizon_steps", _finite_number, lambda v: v >= 0, "a finite number >= 0")
        _require(self, "open_carrot_head_on_steps", _integer, lambda v: v >= 0, "an integer >= 0 (0: off)")
        _require(self, "open_carrot_parked_steps", _finite_number, lambda v: v >= 0, "a finite number >= 0")
        _require(self, "open_carrot_release_attempts", _integer, lambda v: v >= 0, "an integer >= 0 (0: always)")

    @property
    def resolution(self) -> bool:
        """Whether any resolution part is on."""
        return self.right_hand or self.vertex_rule or self.yield_parked or self.priority


def _finite_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and bool(np.isfinite(v))


def _number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and not np.isnan(v)


def _integer(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _require(options, name: str, kind, ok, expected: str) -> None:
    """Raise ``ValueError`` naming ``deadlock.<name>`` unless its value is of ``kind`` and ``ok``."""
    v = getattr(options, name)
    if not (kind(v) and ok(v)):
        raise ValueError(f"deadlock.{name}: expected {expected}, got {v!r}")


def _rotation(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


class Navigator:
    """Per-robot navigation state for one run.

    Parameters
    ----------
    scenario : Scenario
    options : DeadlockOptions
    router : Router, optional
        Waypoint router; by default one is built when the scenario has
        ``regions`` or ``obstacles`` (:mod:`bvcnav.navigation.routing`), else None.
    world : World, optional
        The scenario's free space (built from ``scenario`` if not given); the
        vertex rule computes cells through it.
    """

    def __init__(self, scenario: Scenario, options: DeadlockOptions, router=None, world=None):
        from ..world import World  # world imports cells (numba kernels); keep navigation light to import

        self.scenario = scenario
        self.options = options
        self.world = World(scenario) if world is None else world
        #: (N,) one step ``max_speed * dt`` of each robot, m (per robot in a mixed fleet)
        self._step_lengths = np.asarray(scenario.robot_speeds, dtype=float) * scenario.dt
        #: whether robots differ in radius, weight or speed (navigation.fleet)
        s = self._step_lengths  # (robots converging on a center region slide on purpose: not there)
        self._fleet_mixed = scenario.center is None and (scenario.mixed or (len(s) > 0 and bool(s.min() < s.max())))
        if router is None and (scenario.regions or scenario.obstacles):
            from .congestion import router_options
            from .routing import Router

            kw = dict(
                router_options(options, scenario),
                detour_bound=options.route_detour_bound,
                slowest_bound=options.route_slowest_bound,
            )
            router = Router(scenario, workspace=self.world.model, **kw)
        self.router = router
        self._rerouter = None
        reroute = options.route_recover and options.route_reroute_steps > 0
        if router is not None and reroute and len(router.ws.obstacles):
            from .reroute import Rerouter

            self._rerouter = Rerouter(scenario.n_robots, options.route_reroute_steps)
        # the open carrot's scope (.open_carrot): uniform fleets without routes or a center region;
        # there contacts are resolved by the head-on rules instead of an early slide (.head_on)
        carrot = options.open_carrot_steps > 0 and self.router is None and scenario.center is None
        self._open_carrot_on = carrot and not self._fleet_mixed
        bundle = options.open_carrot_head_on_steps if self._open_carrot_on else 0
        self._head_on_steps = options.head_on_stall_steps or bundle
        self._detour_release = options.detour_release or bundle > 0
        n = scenario.n_robots
        self.goal_phase = np.ones(n, dtype=bool)
        self._nominal: np.ndarray | None = None  # cached center/goal targets, reset on a phase switch
        if scenario.center is not None:
            self.goal_phase = self._in_center(scenario.starts)
        self.stall_count = np.zeros(n, dtype=np.int64)
        self.detour_left = np.zeros(n, dtype=np.int64)
        self.rotating = np.zeros(n, dtype=bool)  # detour rotates the target (right-hand rule)
        self.detour_side = np.ones(n, dtype=np.int64)  # +1 right (clockwise), -1 left
        self.attempts = np.zeros(n, dtype=np.int64)  # consecutive detours without progress
        self.waypoint = np.full((n, 2), np.nan)  # held detour / yield waypoint (NaN: none)
        self.yield_left = np.zeros(n, dtype=np.int64)
        self.ever_stuck = np.zeros(n, dtype=bool)
        self._reached = np.zeros(n, dtype=bool)
        self._holding = np.zeros(n, dtype=bool)  # packing members waiting on purpose (not stalled)
        self.deadlock_events = 0
        self.yield_events = 0
        self.vertex_detours = 0
        self.step = 0
        self.packings = self._plan_packings(scenario)
        self.order = self._plan_order(scenario)
        self.passages = self._plan_passages(scenario)
        from .corridor_lanes import plan_lanes

        self.lanes = plan_lanes(options, scenario, self.router, self.world.model, self._two_way_lanes)
        self.via = np.full((n, 2), np.nan)  # right-offset via points (NaN: none or passed)
        if options.via_offset and router is None and scenario.center is None:
            from .flow import via_points

            self._via_clearance = 2 * scenario.safety_radius + options.via_gap_steps * scenario.max_speed * scenario.dt
            self.via = via_points(
                scenario.starts,
                self._goal_targets(),
                scenario.max_speed,
                self._via_clearance,
                options.via_min_crowd,
            )
        self._via_active = ~np.isnan(self.via[:, 0])
        self.paths = None  # roundabout paths replacing the via polylines (flow.roundabout_paths)
        self._path_active = np.zeros(n, dtype=bool)
        self._path_sigma = np.zeros(n)  # arc length reached along the path, m
        self._path_target = np.full((n, 2), np.nan)  # the path point followed this step, m
        if options.roundabout and self._via_active.any():
            from .flow import roundabout_paths
            from .ring_fit import ring_spacing

            step = scenario.max_speed * scenario.dt  # the ring, optionally in the fleet's mean radius (ring_fit)
            radii = scenario.radii if options.roundabout_mean_radius else None
            ring = ring_spacing(scenario.safety_radius, options.roundabout_gap_steps, step, radii=radii)
            self.paths = roundabout_paths(
                scenario.starts,
                self._goal_targets(),
                self.via,
                radius_scale=ring / self._via_clearance,
                max_radius_fraction=options.roundabout_max_fraction,
            )
            self._path_active = self.paths.active.copy()
            # K_i = 2 pi b_i / c from the via point's right offset b_i (flow.via_points)
            crowd = 2 * np.pi * self.paths.radius / ring
            self._path_active &= crowd >= options.roundabout_min_crowd - 1e-9
            if options.roundabout_max_slowdown < np.inf:  # a capped disc too dense for its ring: lanes, else via
                from .ring_fit import fit_rings

                exempt = None if self.packings is None else self.packings.member >= 0  # spread sets their crowds
                self.paths, slow = fit_rings(
                    scenario, self._goal_targets(), self.via, self.paths, self._path_active, ring,
                    self._via_clearance, options.via_min_crowd, options.roundabout_max_slowdown,
                    options.roundabout_lanes, ring / self._via_clearance, options.roundabout_max_fraction, exempt,
                )  # fmt: skip
                self._path_active &= ~slow
            if scenario.workspace is not None:  # the disc must fit the workspace (r_s clear of its walls)
                from ..geometry.polygon import polygon_halfplanes

                A, b = polygon_halfplanes(np.asarray(scenario.workspace, dtype=float))
                room = (b[None, :] - self.paths.centre @ A.T).min(axis=1) - scenario.safety_radius
                self._path_active &= self.paths.radius <= room
            self._via_active &= ~self._path_active
            self._advance_paths(np.asarray(scenario.starts, dtype=float))
        start_dist = distances(scenario.starts, self.nominal_targets())
        self.best_distance = self._path_remaining(np.asarray(scenario.starts, dtype=float), start_dist)
        self.last_progress = np.zeros(n, dtype=np.int64)
        a = np.deg2rad(options.detour_angle_deg)
        # Lengths in units of r_s (of one step when r_s = 0) and of one step max_speed * dt.
        step = scenario.max_speed * scenario.dt
        unit = scenario.safety_radius if scenario.safety_radius > 0 else step
        self._yield_radius = options.yield_radius_rs * unit
        self._yield_distance = options.yield_distance_rs * unit
        self._vertex_tol = options.vertex_tolerance_rs * unit
        self._progress_tol = options.progress_tolerance_steps * step
        self._offset_clearance = options.offset_clearance_rs * unit
        # make way (yielding.make_way_targets): parked robots off the movers' predicted strips
        self._way_clearance = 2 * scenario.safety_radius + options.make_way_clearance_steps * step
        # a mixed fleet's strips are as wide as each pair needs (r_i + r_j + the same steps)
        self._way_extra = None if scenario.radii is None else scenario.robot_radii - scenario.safety_radius
        # a mover needs (pair_i + pair_j) / 2 of room beside a robot making way (yielding.make_way_in_free_space), m
        self._way_pair = 2 * np.asarray(scenario.robot_radii, dtype=float)
        self._way_reach = options.make_way_horizon_steps * step
        self._aside = np.zeros(n, dtype=bool)  # parked robots off their goals to make way (or returning)
        self._way_target = np.full((n, 2), np.nan)  # their make-way points this step (NaN: none), m
        self._way_stall = np.zeros(n, dtype=np.int64)  # steps stalled short of the make-way point
        self._way_off = np.zeros(n, dtype=np.int64)  # steps left making way for nobody (yielding.make_way_stalls)
        self.velocity = np.zeros((n, 2))  # last step of each robot, m per step
        self.offset_angle = np.zeros(n)  # clockwise right-offset of this step's target, rad
        self.offset_speed = np.ones(n)  # chosen speed of this step's target, fraction of the nominal step
        self._slowed_steps = np.zeros(n, dtype=np.int64)  # consecutive steps at a slower speed candidate
        self._rot_right = _rotation(-a)
        self._rot_left = _rotation(a)
        # per-run constants of the step (the options and speeds do not change during a run)
        self._no_flags = np.zeros(0, dtype=bool)
        self._set_centre(self.scenario)
        self._one_speed = bool(self._step_lengths.min() == self._step_lengths.max())
        self._offset_kw = dict(
            clearance=self._offset_clearance,
            max_angle=np.deg2rad(options.offset_max_deg),
            n_angles=options.offset_angles,
            k_neighbours=options.offset_neighbours,
            rank_margin=options.offset_priority_steps * scenario.max_speed * scenario.dt,
            reciprocal=options.offset_reciprocal_steps * scenario.max_speed * scenario.dt,
            hysteresis=options.offset_hysteresis_steps * scenario.max_speed * scenario.dt,
            behind_deg=float(options.offset_behind_deg),
            neighbour_lists=NeighbourLists(),  # the offset's neighbours, kept across steps (same answers)
        )
        k = options.offset_speeds  # the slower speed candidates (k - 1) / k .. 0 of the nominal step
        self._offset_speeds = np.arange(k - 1, -1, -1) / max(k, 1)
        self._way_rows = 0  # robots with a make-way point this step

    def _set_centre(self, scenario: Scenario) -> None:
        """The center region as :func:`.bookkeeping.arrival_pass` takes it: (2,) centre, m; radius, m (-1: none)."""
        c = scenario.center
        self._centre = np.zeros(2) if c is None else np.array(c.position, dtype=float).reshape(2)
        self._centre_radius = -1.0 if c is None else float(c.radius)

    def retarget(self, rows: np.ndarray, scenario: Scenario, positions: np.ndarray) -> None:
        """Robots ``rows`` got new goals (in ``scenario``): fresh navigation state for them only.

        Parameters
        ----------
        rows : (K,) int array
        scenario : Scenario
            The same robots with the new goals.
        positions : (N, 2) array, m
            Where the robots are now.
        """
        rows = np.asarray(rows, dtype=np.int64)
        if self.router is not None:  # first: it may refuse an unreachable goal, changing nothing
            self.router.replan(rows, positions, np.asarray(scenario.goals)[rows])
        self.scenario = scenario
        self._set_centre(scenario)
        self._nominal = None
        old = self.packings
        self.packings = self._plan_packings(scenario)
        if old is not None and self.packings is not None:
            self.packings.carry_from(old)
        self._holding = np.zeros(scenario.n_robots, dtype=bool) if self.packings is None else self._holding
        if self.order is not None:
            self.order.retarget(rows, positions, scenario.goals)
        if scenario.center is not None:
            self.goal_phase[rows] = self._in_center(np.asarray(positions)[rows])
        self.stall_count[rows] = 0
        self.detour_left[rows] = 0
        self.rotating[rows] = False
        self.detour_side[rows] = 1
        self.attempts[rows] = 0
        self.waypoint[rows] = np.nan
        self.yield_left[rows] = 0
        self.via[rows] = np.nan  # via points belong to the first goals
        self._via_active[rows] = False
        self._path_active[rows] = False
        self._path_target[rows] = np.nan
        self.offset_angle[rows] = 0.0
        self.offset_speed[rows] = 1.0
        self._slowed_steps[rows] = 0
        if self.passages is not None:
            self.passages.release(rows)
        self.best_distance[rows] = distances(np.asarray(positions)[rows], self.nominal_targets()[rows])
        self.last_progress[rows] = self.step

    def _plan_passages(self, scenario: Scenario):
        """The :class:`.passages.PassageRule` of the one-lane gaps between obstacles, or None.

        Sets ``_two_way_lanes``: the keep-right lane rectangles of the two-way gaps (:mod:`.two_way_lanes`).
        """
        opt = self.options
        self._two_way_lanes: list[np.ndarray] = []
        ws = self.world.model
        walls = None if scenario.regions is not None or scenario.workspace is None else scenario.workspace
        if not opt.passage_rule or self.router is None or ws is None:
            return None
        from .passages import PassageRule, find_all_passages
        from .routing import inflated_obstacles

        rs = scenario.safety_radius
        step = float(self._step_lengths.min(initial=scenario.max_speed * scenario.dt))
        unit = rs if rs > 0 else step
        from .passage_gates import open_passages
        from .passage_shapes import workspace_passages

        width = opt.passage_width_rs * unit  # one-lane stretches of the gates (passage_shapes)
        # a non-convex workspace polygon (hull minus pockets): its dead-end caps and bends are no passages
        user = getattr(scenario, "_user_geometry", None) or {}
        room, hull = user.get("workspace"), scenario.workspace
        pockets = room is not None and hull is not None and len(room) != len(hull)
        gates = open_passages(find_all_passages(ws, width, walls=walls), ws)
        found = workspace_passages(gates, ws, width, dead_ends=pockets)
        if opt.passage_two_way_rs < opt.passage_width_rs and found:  # wide gaps with no goal: two-way
            from .passage_shapes import in_passage_boxes, two_way_gaps

            # gaps within the one-lane bound L of a narrower one-lane passage, and lone doors less than 2 L deep,
            # keep their token
            join = 2 * ws.margin + width
            args = (
                scenario.goals,
                ws.margin,
                opt.passage_two_way_rs * unit,
                opt.passage_exit_rs * unit,
                join,
                2 * join,
            )
            wide = two_way_gaps(found, *args)
            if scenario.regions is None:  # corridor regions have lanes of their own (corridor_lanes)
                from .two_way_lanes import crossed_both_ways, two_way_lane_rectangles

                gaps = [p for p, w in zip(found, wide) if w]
                routes = np.concatenate([np.asarray(scenario.starts, dtype=float)[:, None], self.router._wp], axis=1)
                gaps = [p for p, b in zip(gaps, crossed_both_ways(gaps, routes)) if b]  # the files meet inside
                self._two_way_lanes = two_way_lane_rectangles(gaps, opt.lane_min_aspect)
            found = [p for p, w in zip(found, wide) if not w]
            keep = ~two_way_gaps(gates, *args) | in_passage_boxes([g.center for g in gates], found)
            gates = [g for g, k in zip(gates, keep) if k]
        bends = None
        if opt.passage_bends:  # bent one-lane corridors: one token per chain of legs (.passage_bend_rule)
            from .passage_bend_rule import plan_bends

            bends, found = plan_bends(gates, found, ws, width, unit, step, scenario.n_robots, opt)
        if not found and bends is None:
            return None
        A, b = inflated_obstacles(ws, unit)  # parking slots keep r_s beyond the margin from walls

        def free(pts):
            s = np.einsum("kej,nj->nke", A, pts) - b[None]
            return ws.in_regions(pts).any(axis=1) & ~(s.max(axis=2) < 0).any(axis=1)

        straight = PassageRule(
            found,
            scenario.n_robots,
            unit,
            step,
            approach=opt.passage_approach_rs,
            park=opt.passage_park_rs,
            exit=opt.passage_exit_rs,
            free=free,
            # queues need room beside both mouths: not at a gap between an obstacle and the wall
            queue=opt.passage_queue and walls is None,
            stage=opt.passage_stage_rs,
            gap=opt.passage_queue_gap_steps,
            side=opt.passage_queue_side_rs,
            batch=opt.passage_queue_batch,
            deck=opt.passage_door_deck,
            patience=opt.progress_window,
            goal_slots=opt.passage_goal_slots,
            slot_width=opt.passage_goal_slot_width_rs,
            slot_reach=opt.passage_goal_slot_reach_rs,
            lane_order=opt.passage_lane_order,
            route_order=opt.passage_route_order,
            queue_sight=opt.passage_queue_sight,
            file_admission=opt.passage_file_admission,
        )
        if bends is None:
            return straight
        from .passage_bend_rule import PassageRules

        return PassageRules(straight if found else None, bends)

    def _plan_packings(self, scenario: Scenario):
        """The :class:`.packing.Packings` of ``scenario``'s goals, or None (off, routes, center region)."""
        opt = self.options
        if not opt.packing or self.router is not None or scenario.center is not None:
            return None
        from .packing import Packings

        rs = scenario.safety_radius
        step = float(self._step_lengths.min(initial=scenario.max_speed * scenario.dt))
        ws = None if scenario.workspace is None else np.asarray(scenario.workspace, dtype=float)
        plan = Packings(
            scenario.goals,
            safety_radius=rs,
            step=step,
            goal_tolerance=scenario.goal_tolerance,
            gap=opt.pack_gap_rs * rs,
            spread=opt.pack_spread_rs * rs,
            min_robots=opt.pack_min_robots,
            tolerance=opt.pack_tolerance_steps * step,
            workspace=ws,
        )
        return plan if plan.n_packings else None

    def _plan_order(self, scenario: Scenario):
        """The :class:`.arrival_order.ArrivalOrder` of ``scenario`` (``arrival_order``), or None."""
        opt = self.options
        if not opt.arrival_order or scenario.center is not None:
            return None
        from .arrival_order import ArrivalOrder

        return ArrivalOrder(
            scenario.starts,
            scenario.goals,
            safety_radius=scenario.safety_radius,
            step=float(self._step_lengths.min(initial=scenario.max_speed * scenario.dt)),
            goal_tolerance=scenario.goal_tolerance,
            hold_rs=opt.arrival_order_hold_rs,
            patience=opt.arrival_order_patience,
            reach_rs=opt.arrival_order_reach_rs,
            gap_rs=opt.arrival_order_gap_rs,
            queue_rs=opt.arrival_order_queue_rs,
            workspace=self.world.model,
        )

    def _goal_targets(self) -> np.ndarray:
        """(N, 2) goals, members of unfinished packings at their spread / contracting point, m."""
        goals = np.asarray(self.scenario.goals)
        out = goals if self.packings is None else self.packings.targets(goals)
        return out if self.order is None else self.order.targets(out)

    def _in_center(self, positions: np.ndarray) -> np.ndarray:
        c = self.scenario.center
        assert c is not None  # only called for scenarios with a center region
        return distances(positions, c.position) <= c.radius

    def nominal_targets(self) -> np.ndarray:
        """(N, 2) the route waypoint, else the center (phase 1) or goal (phase 2) of each robot, m."""
        sc = self.scenario
        if self.router is not None:
            out = self.router.targets()
            if self.order is not None:  # on the last leg (the waypoint is the goal): hold short of it
                last = np.all(out == np.asarray(sc.goals), axis=1)
                out = np.where(last[:, None], self.order.targets(out), out)
            return out
        if sc.center is None:
            out = self._goal_targets()
            via, path = self._via_active.any(), self._path_active.any()
            if via and path:
                from .bookkeeping import select_targets

                return select_targets(
                    np.asarray(out, dtype=float), self._via_active, self.via, self._path_active, self._path_target
                )
            if via:
                out = np.where(self._via_active[:, None], self.via, out)
            if path:
                out = np.where(self._path_active[:, None], self._path_target, out)
            return out
        if self._nominal is None:
            nominal = np.where(self.goal_phase[:, None], sc.goals, sc.center.position)
            nominal.setflags(write=False)  # shared by every step until a phase switch
            self._nominal = nominal
        return self._nominal

    def targets(self, positions: np.ndarray) -> np.ndarray:
        """(N, 2) target points for this step, m.

        Robots waiting for a one-lane passage aim at their parking slot
        (:mod:`.passages`); otherwise yielding robots aim at their waypoint; detouring robots at their
        vertex-rule waypoint if they hold one, else at the nominal target
        rotated about themselves to their detour side; all others at the
        nominal target.
        """
        out = self._targets(positions)
        if self.lanes is not None:  # keep-right lanes for robots heading for their route target
            assert self.router is not None  # lanes come with routes
            free = np.all(out == self.nominal_targets(), axis=1) & ~self._reached
            out = self.lanes.targets(positions, out, self.router.region, free)
        out = out if self.passages is None else self.passages.targets(out)
        if self.router is not None and self.passages is None:
            sc, opt = self.scenario, self.options
            step = sc.max_speed * sc.dt
            free = np.all(out == self.nominal_targets(), axis=1) & ~self._reached  # heading for their waypoint
            if opt.route_carrot_steps > 0:  # aim at a carrot on the way (routing.Router.carrot_targets)
                out = self.router.carrot_targets(positions, out, free, opt.route_carrot_steps * step)
            if opt.give_way:  # in contact with crossing targets: give way / keep right (navigation.give_way)
                contact = 2 * sc.safety_radius + opt.give_way_gap_steps * step
                reach = max(opt.route_carrot_steps, 1.0) * step
                out = self.router.give_way_targets(positions, out, free, contact, reach, self.velocity, 0.5 * step)
        elif self.router is None and self.options.fleet_carrot_steps > 0 and self._fleet_mixed:
            from .fleet import own_carrot_targets  # mixed fleets: a carrot in each robot's own steps

            free = np.all(out == self.nominal_targets(), axis=1) & ~self._reached
            out = own_carrot_targets(positions, out, free, self.options.fleet_carrot_steps * self._step_lengths)
        elif self._open_carrot_on:
            out = self._open_carrot(positions, out)
        if self.options.crossing_yield:
            out = self._crossing_yield(positions, out)
        return out

    def _crossing_yield(self, positions: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Robots whose path crosses an earlier robot's slow down to pass behind it (:mod:`.crossing_yield`)."""
        from .crossing_yield import crossing_yield_targets

        sc, opt = self.scenario, self.options
        step = sc.max_speed * sc.dt
        rows = ~self._reached & ~self._holding
        out, _ = crossing_yield_targets(
            positions, out, rows,
            safety_radius=sc.safety_radius, gap=opt.crossing_yield_gap_steps * step,
            reach=opt.crossing_yield_reach_steps * step, step=step, moves=self.velocity, moving=0.5 * step,
            sin_min=opt.crossing_yield_sin,
        )  # fmt: skip
        return out

    def _open_carrot(self, positions: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Robots whose straight step is free aim ``open_carrot_steps`` ahead (:mod:`.open_carrot`)."""
        from .open_carrot import open_carrot_targets

        sc, opt = self.scenario, self.options
        step = sc.max_speed * sc.dt
        rows = self._free_targets & ~self._reached & ~self._holding
        clearance = 2 * sc.safety_radius + opt.open_carrot_gap_steps * step
        reach, horizon = opt.open_carrot_steps * step, opt.open_carrot_horizon_steps
        return open_carrot_targets(
            positions, out, rows, self.velocity, reach, clearance, horizon, step,
            parked=self._reached, parked_horizon=opt.open_carrot_parked_steps,
        )  # fmt: skip

    def _targets(self, positions: np.ndarray) -> np.ndarray:
        nominal = self.nominal_targets()
        if self._via_active.any():
            nominal = self._carrot(positions, nominal, self._via_active)
        # a robot without progress for progress_window steps drops the offset (it can livelock
        # against parked robots); if it then stalls, the deadlock resolution takes over
        detour, yielding, free, special = target_flags(
            self.detour_left, self.rotating, self.yield_left, self.step, self.last_progress,
            self.options.progress_window, self._reached, self._holding, self._aside,
        )  # fmt: skip
        self._free_targets = free & ~yielding & ~detour  # the open carrot's robots (.open_carrot)
        offset = self._offset_targets(positions, nominal, free)
        if self._way_rows:
            way = ~np.isnan(self._way_target[:, 0]) & ~yielding
            if way.any():
                offset = nominal.copy() if offset is None else offset
                offset[way] = self._way_target[way]
        if not special:
            return nominal if offset is None else offset
        out = nominal.copy() if offset is None else offset
        rel = nominal - positions
        right = detour & (self.detour_side > 0)
        left = detour & (self.detour_side < 0)
        if right.any():
            out[right] = positions[right] + rel[right] @ self._rot_right.T
        if left.any():
            out[left] = positions[left] + rel[left] @ self._rot_left.T
        held = ((self.detour_left > 0) | yielding) & ~np.isnan(self.waypoint[:, 0])
        out[held] = self.waypoint[held]
        return out

    def _offset_targets(self, p: np.ndarray, nominal: np.ndarray, free: np.ndarray) -> np.ndarray | None:
        """Targets with the predictive right offset (:mod:`.flow`) for robots ``free``, or None if off."""
        opt = self.options
        prev = self.offset_angle.copy() if opt.offset_hysteresis_steps > 0 else None  # the previous step's angles
        self.offset_angle[:] = 0.0
        self.offset_speed[:] = 1.0
        if not opt.right_offset or self.router is not None:  # routed robots keep their legs clear of walls
            return None
        sc = self.scenario
        no_flags = self._no_flags
        # One compiled pass (bookkeeping.offset_inputs): rel = t - p; active: free robots farther
        # than the clearance from their targets, not home, not contracting (contraction targets
        # are exact); their steps; the look-ahead of each robot (with offset_until_target: until
        # it reaches its target, the center region's rim in phase 1).
        p = np.asarray(p, dtype=float)
        rel, steps, active, horizons, n_active = offset_inputs(
            p, np.asarray(nominal, dtype=float), free, self._reached,
            no_flags if self.packings is None else self.packings.contracting(),
            float(self._offset_clearance), float(sc.max_speed * sc.dt), float(opt.offset_horizon_steps),
            no_flags if sc.center is None else self.goal_phase, 0.0 if sc.center is None else float(sc.center.radius),
        )  # fmt: skip
        group = centres = None
        if opt.offset_on_paths and self._path_active.any():  # roundabout followers (flow, "Hysteresis ...")
            assert self.paths is not None
            on = self._path_active & free & ~self._reached
            left = (self.paths.length - self._path_sigma) / (sc.max_speed * sc.dt)
            active = active | on
            horizons = np.where(on, np.minimum(opt.offset_horizon_steps, np.maximum(left, 0.0)), horizons)
            n_active = int(active.sum())
            group, centres = self._path_active, self.paths.centre
        if n_active == 0:
            return None
        if sc.speeds is not None:  # a mixed fleet: each robot predicted at its own speed (navigation.fleet)
            from .fleet import own_offset_steps

            left = np.hypot(rel[:, 0], rel[:, 1])
            if sc.center is not None:
                left = np.where(self.goal_phase, left, left - sc.center.radius)
            steps, horizons = own_offset_steps(rel, steps, horizons, self._step_lengths, opt.offset_horizon_steps, left)
        # Parked robots in the way make way (yielding.py); the others are passed: no conflict.
        seen = None
        if opt.offset_ignores_parked and opt.make_way and (self._reached.any() or self._aside.any()):
            seen = ~(self._reached | self._aside)
        # priority by distance to go; not in a fleet of mixed speeds, where distance is not time to
        # go (measured: mixed_circle 784 -> 600 steps without it; ranking by time instead made
        # mixed(60, 2) gridlock)
        rank = distances(p, self._goal_targets()) if opt.offset_priority_steps < np.inf and self._one_speed else None
        # RVO penalty (flow, "Crowds") for robots heading for their goals; robots converging on the
        # center region's centre (phase 1, a certain conflict) keep the decisive smallest free angle
        w = opt.offset_penalty_steps * sc.max_speed * sc.dt
        penalty = w if sc.center is None else np.where(self.goal_phase, w, 0.0)
        rules = dict(previous=prev, group=group, centres=centres, group_radius=getattr(self, "_via_clearance", 0.0))
        if opt.offset_speeds > 0:  # speed candidates (flow, "Speed candidates"); waiting bounded
            rules["min_speed"] = np.where(self._slowed_steps >= opt.offset_wait_steps, 1.0, 0.0)
        if seen is None:  # fresh (N,) float64 arrays of the offset kernels' driver (flow._run_offset)
            a, u = self._offset_angles(p, steps, self.velocity, active, horizons, rank=rank, penalty=penalty, **rules)
        else:
            a, u = np.zeros(len(p)), np.ones(len(p))
            q, sq, vq, aq, hq = compact_rows(seen, p, steps, self.velocity, active, horizons)
            rq = None if rank is None else rank[seen]
            sub = {k: (v[seen] if isinstance(v, np.ndarray) else v) for k, v in rules.items()}
            a[seen], u[seen] = self._offset_angles(
                q, sq, vq, aq, hq, rank=rq, penalty=np.broadcast_to(penalty, len(p))[seen], **sub
            )
        self.offset_angle[:] = a
        out = offset_rotate(p, np.asarray(nominal, dtype=float), rel, a)  # None if no target turned clockwise
        ccw = a < 0  # passing behind a crossing neighbour (offset_behind_deg): counter-clockwise
        if ccw.any():
            out = np.array(nominal, dtype=float) if out is None else out
            c, s = np.cos(a[ccw]), np.sin(a[ccw])
            r = rel[ccw]
            out[ccw] = p[ccw] + np.column_stack([c * r[:, 0] + s * r[:, 1], -s * r[:, 0] + c * r[:, 1]])
        if opt.offset_speeds > 0:
            slow = u < 1.0
            self.offset_speed[:] = u
            self._slowed_steps = np.where(slow, self._slowed_steps + 1, 0)
            if slow.any():  # the target u R(-a) s_i, within one step: the controller realises speed u
                out = np.array(nominal, dtype=float) if out is None else out
                c, s = np.cos(a[slow]), np.sin(a[slow])
                r = steps[slow] * u[slow, None]
                out[slow] = p[slow] + np.column_stack([c * r[:, 0] + s * r[:, 1], -s * r[:, 0] + c * r[:, 1]])
        return out

    def _offset_angles(
        self,
        p: np.ndarray,
        steps: np.ndarray,
        velocity: np.ndarray,
        active: np.ndarray,
        horizons: np.ndarray,
        rank: np.ndarray | None = None,
        penalty: float | np.ndarray = 0.0,
        **rules,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(M,) clockwise offset angles of robots ``p`` (the robots seen as conflicts), rad; (M,) speed fractions."""
        opt = self.options
        kw = dict(self._offset_kw, penalty=penalty, rank=rank, **rules)
        if not opt.offset_until_target:
            horizons = np.full(len(p), float(opt.offset_horizon_steps))
        if opt.offset_speeds > 0:
            return right_offset_velocities(p, steps, velocity, active, horizons, speeds=self._offset_speeds, **kw)
        return right_offset_angles_until(p, steps, velocity, active, horizons, **kw), np.ones(len(p))

    def _carrot(self, p: np.ndarray, nominal: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Targets of robots ``rows`` pulled to at most ``via_carrot_steps`` steps away along ``nominal - p``.

        The closest point of a cell to a far target can lie along a cell edge
        in another direction (a robot in a ring's wedge-shaped cell slides
        radially); a near target keeps the step in the intended direction.
        """
        from .flow import carrot_targets

        sc = self.scenario
        return carrot_targets(p, nominal, rows, self.options.via_carrot_steps * sc.max_speed * sc.dt)

    def _advance_paths(self, p: np.ndarray) -> np.ndarray:
        """Move each path follower's progress to its closest path point and its target ``via_carrot_steps`` on.

        Progress never goes back (a robot pushed off its path is pulled on
        from where it got to); a robot whose target reaches the goal leaves
        the path and heads for the goal. Returns those robots' indices.
        """
        assert self.paths is not None
        sc = self.scenario
        reach = self.options.via_carrot_steps * sc.max_speed * sc.dt
        return self.paths.advance(p, self._path_active, self._path_sigma, self._path_target, reach)

    def _path_remaining(self, p: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """``dist`` with path followers' distance replaced by what is left of their path, m."""
        if not self._path_active.any():
            return dist
        assert self.paths is not None
        return self.paths.remaining(p, self._path_active, self._path_sigma, self._path_target, dist)

    def _drop_passed_via(self, p: np.ndarray) -> None:
        """Robots within one step (or the via clearance) of their via point, or past it, head for the goal."""
        from .flow import passed_via_points

        sc = self.scenario
        reach = max(sc.max_speed * sc.dt, self._offset_clearance)
        done = passed_via_points(p, self.via, self._goal_targets(), self._via_active, reach)
        if done.any():
            self._via_active[done] = False
            self.best_distance[done] = np.inf

    def reached(self, positions: np.ndarray) -> np.ndarray:
        """(N,) bool, robots within goal_tolerance of their goals."""
        sc = self.scenario
        return distances(positions, sc.goals) <= sc.goal_tolerance

    @property
    def stuck(self) -> np.ndarray:
        """(N,) bool, robots currently flagged stuck (standing still)."""
        return self.stall_count >= self.options.stall_steps

    @property
    def no_progress(self) -> np.ndarray:
        """(N,) bool, unfinished robots without progress for progress_window steps."""
        idle = self._reached | self._holding | self._aside
        return (self.step - self.last_progress >= self.options.progress_window) & ~idle

    @property
    def flagged(self) -> np.ndarray:
        """(N,) bool, robots currently stuck or without progress."""
        return self._flag_pass()[0]

    @property
    def n_flagged(self) -> int:
        """Robots currently stuck or without progress."""
        return int(self._flag_pass()[1])

    def _flag_pass(self):
        opt = self.options
        return flag_pass(
            self.stall_count, opt.stall_steps, self.step, self.last_progress, opt.progress_window,
            self._reached, self._holding, self._aside,
        )  # fmt: skip

    def final_status(self, positions: np.ndarray) -> np.ndarray:
        """(N,) str status at the end of a run: reached, deadlock or timeout."""
        reached = self.reached(positions)
        return np.where(reached, "reached", np.where(self.flagged, "deadlock", "timeout")).astype("<U8")

    def holds(self, positions: np.ndarray) -> np.ndarray:
        """(N,) str, the rule holding each robot on purpose now (``""``: none; one of :data:`HOLD_RULES`).

        ``passage`` (waiting for, or staging at, a one-lane passage), ``packing`` (a member of a dense
        goal packing waiting at its spread point or contracting), ``order`` (kept short of its goal
        until a deeper robot has passed, :mod:`.arrival_order`), ``junction`` (stopped before a
        corridor junction), ``make_way`` (a parked robot stepped off its goal for a mover, or returning),
        ``detour`` (a flagged robot on its right-hand detour), ``yield`` (stepping aside for a flagged
        robot). The first that applies, in that order, is given.
        """
        n = len(self.stall_count)
        out = np.full(n, "", dtype="<U8")
        rules: list[tuple[str, np.ndarray | None]] = [
            ("yield", self.yield_left > 0),
            ("detour", self.detour_left > 0),
            ("make_way", self._aside),
            ("junction", self.lanes.waiting if self.lanes is not None and len(self.lanes.waiting) == n else None),
            ("order", self.order.held if self.order is not None else None),
            ("packing", self.packings.holding(np.asarray(positions)) if self.packings is not None else None),
            ("passage", self.passages.holding if self.passages is not None else None),
        ]
        for name, on in rules:  # later rules win: the order of the docstring
            if on is not None:
                out[np.asarray(on, dtype=bool)] = name
        out[self.reached(positions) & (out != "make_way")] = ""  # at the goal: nothing holds it
        return out

    def metrics(self) -> dict:
        """Deadlock metrics of the run so far (``deadlock_events``, ``robots_ever_stuck``)."""
        return {"deadlock_events": int(self.deadlock_events), "robots_ever_stuck": int(self.ever_stuck.sum())}

    def update(self, before: np.ndarray, after: np.ndarray) -> None:
        """Advance phases, detection counters, detours and yields after one step.

        Parameters
        ----------
        before, after : (N, 2) arrays, m
            Positions at the start and end of the step.
        """
        opt = self.options
        if self._plain_update():
            was_flagged, nominal, dist, hold, moved = self._update_plain(before, after)
        else:
            was_flagged, nominal, dist, hold, moved = self._update_general(before, after)
        if opt.make_way:
            self._update_make_way(after, nominal, dist, moved)
        # A yielding robot waiting at its waypoint is where it was sent: not stalled.
        self.stall_count, self.detour_left, self.yield_left, flagged, events = stall_pass(
            moved, self._step_lengths, float(opt.stall_speed_fraction), self._reached, hold,
            self._aside, self.stall_count, self.detour_left, self.yield_left, self.waypoint,
            opt.stall_steps, self.step, self.last_progress, opt.progress_window, was_flagged, self.ever_stuck,
        )  # fmt: skip
        self.deadlock_events += int(events)
        if not opt.resolution:
            return
        sc = self.scenario
        # not with a center region: robots converge on it on purpose and jam there (measured on
        # circle(): 364 -> 495 steps with these rules, 563 with them in phase 2 only)
        if (self._head_on_steps > 0 or self._detour_release) and sc.center is None:
            self._head_on_pass(after, nominal, flagged)
        trigger = flagged if opt.resolve_livelock else self.stuck
        if self._head_on_steps > 0 and opt.resolve_livelock:
            trigger = trigger | self.stuck  # head-on pairs flagged early this step start now
        if not trigger.any():
            return
        start = trigger & (self.detour_left == 0) & (self.yield_left == 0)
        abandon = start & self._path_active  # a roundabout path that got a robot stuck: head for the goal
        if abandon.any():
            self._path_active[abandon] = False
            self._path_target[abandon] = np.nan
            self.best_distance[abandon] = np.inf
            nominal = self.nominal_targets()
            dist = distances(after, nominal)
        if start.any():
            self._start_resolution(np.flatnonzero(start), after, nominal, dist)

    def _plain_update(self) -> bool:
        """Whether no rule of the update's middle part runs this step (:meth:`_update_plain` applies).

        No routes, passages, packings, arrival order or lanes, and no robot on
        a via point or a roundabout path.
        """
        return (
            self.router is None
            and self.passages is None
            and self.packings is None
            and self.order is None
            and self.lanes is None
            and not self._via_active.any()
            and not self._path_active.any()
        )

    def _update_plain(self, before: np.ndarray, after: np.ndarray) -> tuple:
        """:meth:`_update_general` when :meth:`_plain_update` holds, in one compiled pass (bit for bit).

        Returns
        -------
        was_flagged : (N,) bool; nominal : (N, 2) m; dist : (N,) m; hold : (N,) bool; moved : (N,) m
        """
        sc, opt = self.scenario, self.options
        # flag_pass of the state before the step, arrival_pass, the distances to the nominal
        # targets and progress_pass (bookkeeping.update_core_pass)
        was_flagged, self._reached, n_switched, dist, self.best_distance, self.last_progress, moved, self.velocity = (
            update_core_pass(
                np.ascontiguousarray(after, dtype=float), np.ascontiguousarray(before, dtype=float),
                np.ascontiguousarray(sc.goals, dtype=float), float(sc.goal_tolerance), self._centre,
                self._centre_radius, self.goal_phase, self.stall_count, opt.stall_steps, self.step,
                self.last_progress, opt.progress_window, self._reached, self._holding, self._aside,
                self.best_distance, float(self._progress_tol), self.detour_left, self.attempts,
            )
        )  # fmt: skip
        self.step += 1
        if n_switched:
            self._nominal = None
        return was_flagged, self.nominal_targets(), dist, self._holding, moved

    def _update_general(self, before: np.ndarray, after: np.ndarray) -> tuple:
        """The update's first part: flags of before, arrivals, the rules' state, progress.

        Returns
        -------
        was_flagged : (N,) bool; nominal : (N, 2) m; dist : (N,) m; hold : (N,) bool; moved : (N,) m
        """
        sc = self.scenario
        was_flagged = self.flagged
        self.step += 1
        # reached(after) and, with a center region, _in_center(after) & ~goal_phase in one compiled pass
        self._reached, switched, n_switched = arrival_pass(
            np.ascontiguousarray(after, dtype=float), np.ascontiguousarray(sc.goals, dtype=float),
            float(sc.goal_tolerance), self._centre, self._centre_radius, self.goal_phase,
        )  # fmt: skip
        if n_switched:
            self.goal_phase |= switched
            self._nominal = None
            self.best_distance[switched] = np.inf
        if self.router is not None:  # robots waiting for a passage keep their leg (its region)
            hold = None
            if self.passages is not None:  # staging robots out of sight of their point follow their route
                from .passage_gates import route_hold

                hold = route_hold(self.passages)
            # the passage rule's parking slots and staging points lie out of sight of the routes on
            # purpose: where it guides robots, none goes back a leg on losing sight (routing.Router)
            steady = None if self.passages is None and self.options.route_recover else True
            sight = self.options.route_sight_rs * self.scenario.safety_radius
            switched = self.router.update(after, hold=hold, steady=steady, sight=sight)
            self.best_distance[switched] = np.inf  # a new waypoint
            if self._rerouter is not None:  # waypoint hidden in a pocket of an obstacle: route anew (.reroute)
                follow = ~self._reached & ~self._holding & (self.detour_left == 0) & (self.yield_left == 0)
                if hold is not None:
                    follow &= ~hold
                if self._way_rows:
                    follow &= np.isnan(self._way_target[:, 0])
                self.best_distance[self._rerouter.update(self.router, after, follow)] = np.inf
        if self.passages is not None:
            assert self.router is not None  # passages come with routes
            self.passages.update(after, self.router._wp, self.router.leg)
            self._holding = self.passages.holding.copy()
            self.best_distance[self._holding] = np.inf  # parked on purpose; progress restarts after
        if self.packings is not None:
            self.packings.update(after)
            self._holding = self.packings.holding(after)
            self.best_distance[self._holding] = np.inf  # the contraction moves their targets
        if self.order is not None:  # goals on a deeper follower's lane park last (.arrival_order)
            held = self.order.held.copy()
            exempt = self._aside if self.packings is None else self._aside | (self.packings.member >= 0)
            self.order.update(after, self._reached, exempt)
            base = self._holding if self.packings is not None or self.passages is not None else False
            self._holding = base | self.order.holding(after)  # the other rules set theirs anew this step
            self.best_distance[held != self.order.held] = np.inf  # a new target
        lane_wait = self.lanes.waiting if self.lanes is not None and len(self.lanes.waiting) else None
        if lane_wait is not None:  # stopped before a corridor junction on purpose
            self.best_distance[lane_wait] = np.inf
        if self._via_active.any():
            self._drop_passed_via(after)
        if self._path_active.any():
            self.best_distance[self._advance_paths(after)] = np.inf  # now heading for the goal
        nominal = self.nominal_targets()
        dist = distances(after, nominal)
        left = self._path_remaining(after, dist)  # a path target moves on: progress is along the path
        # robots stopped before a corridor junction on purpose count as holding (progress, not stalled)
        hold = self._holding if lane_wait is None else (self._holding | lane_wait)

        # Progress (a new best distance, reached, waiting on purpose); progress since the last
        # attempt means the last detour worked (attempts restart). One compiled pass (bookkeeping.py).
        self.best_distance, self.last_progress, moved, self.velocity = progress_pass(
            np.asarray(after, dtype=float), np.asarray(before, dtype=float), left, self.best_distance,
            float(self._progress_tol), self._reached, hold, self._aside, self.step,
            self.last_progress, self.detour_left, self.attempts,
        )  # fmt: skip
        return was_flagged, nominal, dist, hold, moved

    def _update_make_way(self, p: np.ndarray, nominal: np.ndarray, dist: np.ndarray, moved: np.ndarray) -> None:
        """Make-way points of parked robots in the movers' predicted strips (:mod:`.yielding`)."""
        goals = np.asarray(self.scenario.goals, dtype=float)
        opt = self.options
        # an episode stalled short of its point for stall_steps ends: back to the goal as a mover (it
        # stalls, is flagged and the deadlock rules act), no make way for the next stall_steps steps
        # (yielding.make_way_stalls, in one compiled pass)
        p = np.ascontiguousarray(p, dtype=float)
        self._way_stall, self._way_off = make_way_stall_pass(
            p, self._way_target, np.ascontiguousarray(moved, dtype=float), self._step_lengths,
            float(opt.stall_speed_fraction), self._way_stall, self._way_off, int(opt.stall_steps),
            int(opt.stall_steps), self._aside,
        )  # fmt: skip
        if self._way_rows:
            self._way_target[:] = np.nan
            self._way_rows = 0
        if not (self._reached.any() or self._aside.any()):  # nobody parked (make_way_inputs would find none)
            return
        # back at the goal: parked again; parked robots that are busy (holding, yielding, detouring,
        # moved by a contraction) do not make way; movers predict min(max(dist, |p - g|), reach)
        u, length, movers, parked = make_way_inputs(
            p, np.asarray(nominal, dtype=float), np.asarray(dist, dtype=float), goals, self._reached,
            self._aside, self._holding, self.yield_left, self.detour_left,
            np.zeros(0, dtype=bool) if self.packings is None else self.packings.contracting(),
            float(self._way_reach),
        )  # fmt: skip
        parked &= self._way_off == 0
        if not parked.any():  # nobody to make way (make_way_targets would return no rows)
            return
        mw = make_way_targets(p, u, length, movers, parked, goals, self._way_clearance, self._way_extra)
        if opt.make_way_walls and self.world.model is not None:
            mw = make_way_in_free_space(mw, p, goals, self._way_pair, self.world.model)
        self._way_target[mw.rows] = mw.targets
        self._aside[mw.rows] = True
        self._way_rows = len(mw.rows)

    # ------------------------------------------------------------ resolution

    def _head_on_pass(self, p: np.ndarray, nominal: np.ndarray, flagged: np.ndarray) -> None:
        """Flag head-on stalls early and end right-hand detours whose way ahead is open (:mod:`.head_on`)."""
        from .head_on import head_on_state

        sc, opt = self.scenario, self.options
        step = sc.max_speed * sc.dt
        idle = self._reached | self._holding | self._aside
        radii = None if sc.radii is None else sc.robot_radii
        rs = sc.safety_radius if radii is None else float(np.min(radii))
        early, free = head_on_state(
            p, nominal, self.stall_count, self.detour_left, idle,
            contact=2 * rs + opt.head_on_gap_steps * step, min_stall=self._head_on_steps, radii=radii,
        )  # fmt: skip
        if self._head_on_steps > 0 and early.any():
            new = early & ~flagged
            self.deadlock_events += int(new.sum())
            self.ever_stuck |= early
            self.stall_count[early] = np.maximum(self.stall_count[early], opt.stall_steps)
        if self._detour_release:
            done = free & ~idle & self.rotating & (self.detour_left > 0) & np.isnan(self.waypoint[:, 0])
            if opt.open_carrot_release_attempts > 0:  # repeated attempts: the escalated detour runs out
                done &= self.attempts <= opt.open_carrot_release_attempts
            if done.any():
                self.detour_left[done] = 0

    def _start_resolution(self, idx: np.ndarray, p: np.ndarray, nominal: np.ndarray, dist: np.ndarray) -> None:
        """Start detours for flagged robots ``idx`` and make blockers yield."""
        opt = self.options
        # A fresh chance before a robot is flagged stuck again.
        self.stall_count[idx] = 0
        self.attempts[idx] += 1
        k = np.minimum(self.attempts[idx], opt.max_escalation)
        self.detour_left[idx] = max(opt.detour_steps, 1) * k
        self.rotating[idx] = opt.right_hand
        if opt.flip_after > 0:
            # attempts 1..f on the right, f+1..2f on the left, ...
            self.detour_side[idx] = np.where(((self.attempts[idx] - 1) // opt.flip_after) % 2 == 0, 1, -1)
        if opt.vertex_rule:
            self._vertex_waypoints(idx, p, nominal, dist)
        if opt.yield_parked or opt.priority:
            self._make_blockers_yield(idx, p, nominal, dist)

    def _vertex_waypoints(self, idx: np.ndarray, p: np.ndarray, nominal: np.ndarray, dist: np.ndarray) -> None:
        cells = self.world.cells(p, nominal, region=None if self.router is None else self.router.region)
        for i in idx:
            poly = cells.cell(int(i))
            m = len(poly)
            if m < 3:
                continue
            gap = np.linalg.norm(poly - p[i], axis=1)
            v = int(np.argmin(gap))
            if gap[v] > self._vertex_tol:
                continue
            # CCW boundary: the previous vertex is clockwise = to the robot's right
            # when it faces out of the cell; the next vertex is to its left.
            step = -1 if self.detour_side[i] > 0 else 1
            for k in range(1, m):
                w = poly[(v + step * k) % m]
                e = w - p[i]
                length = np.linalg.norm(e)
                if length > 5e-6 * self._step_lengths[i]:  # 1e-6 m at the default step
                    break
            else:
                continue
            reach = max(dist[i], float(self._step_lengths[i]) * self.options.detour_steps)
            self.waypoint[i] = p[i] + e / length * reach
            self.vertex_detours += 1

    def _make_blockers_yield(self, idx: np.ndarray, p: np.ndarray, nominal: np.ndarray, dist: np.ndarray) -> None:
        opt = self.options
        contracting = np.zeros(len(p), dtype=bool) if self.packings is None else self.packings.contracting()
        # who could yield at all (the loop below skips everyone else): not yielding, detouring or
        # contracting; parked (home or holding) with yield_parked, moving with priority
        parked = self._reached | self._holding
        can = (self.yield_left == 0) & (self.detour_left == 0) & ~contracting
        can &= (parked & opt.yield_parked) | (~parked & opt.priority)
        if not can.any():
            return
        # the distances to the goals rank moving robots (priority); parked robots need none
        remaining = distances(p, self.scenario.goals) if opt.priority else np.zeros(0)
        # one compiled pass over the flagged robots and their neighbours within the yield radius
        # (.yield_kernels; the loop it replaced is tests/_yield_reference.py)
        self.yield_events += blockers_yield(
            np.asarray(idx, dtype=np.int64), np.ascontiguousarray(p, dtype=float),
            np.ascontiguousarray(nominal, dtype=float), np.ascontiguousarray(dist, dtype=float), remaining,
            self._reached, self._holding, contracting, self.detour_left, self.yield_left,
            opt.yield_parked, opt.priority, self._yield_radius, self._yield_distance, opt.yield_steps, self.step,
            self.waypoint, self.stall_count, self.last_progress, self.best_distance,
        )  # fmt: skip
