"""The virtual robot world: Box2D physics for the walls, the robot body and the people, a fixed-step clock
owned by the simulation, the LiDAR, the camera and wheel odometry. Everything random draws from one seeded
generator per concern, so the same seed gives the same trajectory.

People are dynamic Box2D circles (70 kg) the LiDAR sees: each walks a closed route or a seeded random
walk, rounds the robot when it is close ahead, and moves on to its next target when one stays out of
reach for PERSON_STUCK_S. They collide with the walls and the robot, not with each other.

Safe state: wheel speeds are held for command_timeout_s of simulated time; a robot whose commands stop
(a crashed agent, a lost CAN link) stops instead of driving on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pnav.clock import ManualClock
from pnav.errors import PnavError
from pnav.profile import Profile
from pnav_sim.world.body import BodySpec, body_from_profile
from pnav_sim.world.camera import CameraSpec, camera_from_profile
from pnav_sim.world.kinematics import Twist
from pnav_sim.world.layouts import Layout, PersonSpec, Point, Pose
from pnav_sim.world.lidar import (
    FloatArray,
    LidarSpec,
    Scan,
    apply_noise,
    cast_box2d,
    cast_numpy,
    lidar_from_profile,
)

DEFAULT_STEP_S = 0.01
PERSON_MASS_KG = 70.0
PERSON_STUCK_S = 3.0
MAX_PEOPLE = 50  # a bound for bad input: Box2D crashes (SIGSEGV) long before 100,000 bodies
GIVE_WAY_GAP_M = 0.6
# People pass through each other (one negative Box2D group): two walkers meeting head-on in a narrow lane
# would otherwise block each other for good. They still collide with the walls and the robot.
PEOPLE_GROUP = -1
WALLS, PERSON = "walls", "person"  # Box2D userData: pybox2d hands out a new wrapper per access


def wrap_angle(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class Odometry:
    """Wheel odometry in its own frame (starting at the origin), integrated from the wheel speeds."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    distance_m: float = 0.0

    @property
    def pose(self) -> Pose:
        return (self.x_m, self.y_m, self.yaw_rad)

    def integrate(self, twist: Twist, dt_s: float) -> None:
        cos_yaw, sin_yaw = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        self.x_m += (twist.linear_x_m_s * cos_yaw - twist.linear_y_m_s * sin_yaw) * dt_s
        self.y_m += (twist.linear_x_m_s * sin_yaw + twist.linear_y_m_s * cos_yaw) * dt_s
        self.yaw_rad = wrap_angle(self.yaw_rad + twist.angular_z_rad_s * dt_s)
        self.distance_m += math.hypot(twist.linear_x_m_s, twist.linear_y_m_s) * dt_s


class _Person:
    """One walker: its Box2D body and where it is heading."""

    def __init__(self, spec: PersonSpec, body: Any, rng: np.random.Generator, layout: Layout) -> None:
        self.spec = spec
        self.body = body
        self.rng = rng
        self.layout = layout
        self.route_index = 0
        self.target: Point = spec.route[0] if spec.route else spec.start
        self.best_distance_m = math.inf
        self.since_progress_s = 0.0
        if not spec.route:
            self._new_target()

    def _new_target(self) -> None:
        area = self.spec.walk_area or self.layout.walk_area or self.layout.grid.extent_m
        for _ in range(50):
            x = float(self.rng.uniform(area[0], area[2]))
            y = float(self.rng.uniform(area[1], area[3]))
            if _clear(self.layout, x, y, self.spec.radius_m):
                self.target = (x, y)
                break
        self.best_distance_m = math.inf
        self.since_progress_s = 0.0

    def _next_target(self) -> None:
        if self.spec.route:
            self.route_index = (self.route_index + 1) % len(self.spec.route)
            self.target = self.spec.route[self.route_index]
            self.best_distance_m = math.inf
            self.since_progress_s = 0.0
        else:
            self._new_target()

    def steer(self, dt_s: float, robot_xy: tuple[float, float], robot_radius_m: float) -> None:
        """Walk at the target; around the robot when it is close ahead; on to the next target when one
        cannot be reached (blocked by a parked robot or a wall) for PERSON_STUCK_S."""
        x, y = self.body.position
        dx, dy = self.target[0] - x, self.target[1] - y
        distance = math.hypot(dx, dy)
        if distance < 0.1:
            self._next_target()
            return
        if distance < self.best_distance_m - 0.05:
            self.best_distance_m = distance
            self.since_progress_s = 0.0
        else:
            self.since_progress_s += dt_s
            if self.since_progress_s > PERSON_STUCK_S:
                self._next_target()
                return
        heading_x, heading_y = self._around_robot(
            x, y, dx / distance, dy / distance, robot_xy, robot_radius_m
        )
        speed = min(self.spec.speed_m_s, distance / dt_s)
        self.body.linearVelocity = (speed * heading_x, speed * heading_y)
        self.body.angularVelocity = 0.0

    def _around_robot(
        self, x: float, y: float, ux: float, uy: float, robot_xy: tuple[float, float], robot_radius_m: float
    ) -> tuple[float, float]:
        """The walking direction: (ux, uy) at the target, unless the robot is within GIVE_WAY_GAP_M ahead;
        then round it on the side nearer the target, pushed outwards the closer it is."""
        rx, ry = robot_xy[0] - x, robot_xy[1] - y
        robot_distance_m = math.hypot(rx, ry)
        gap_m = robot_distance_m - robot_radius_m - self.spec.radius_m
        if gap_m > GIVE_WAY_GAP_M or robot_distance_m < 1e-6 or rx * ux + ry * uy <= 0.0:
            return ux, uy
        to_robot_x, to_robot_y = rx / robot_distance_m, ry / robot_distance_m
        tangent_x, tangent_y = to_robot_y, -to_robot_x  # passing the robot on its right-hand side
        if tangent_x * ux + tangent_y * uy < 0.0:
            tangent_x, tangent_y = -tangent_x, -tangent_y
        push = min(max(1.0 - gap_m / GIVE_WAY_GAP_M, 0.0), 1.0)
        heading_x, heading_y = tangent_x - push * to_robot_x, tangent_y - push * to_robot_y
        norm = math.hypot(heading_x, heading_y)
        return heading_x / norm, heading_y / norm


def _clear(layout: Layout, x: float, y: float, radius_m: float) -> bool:
    grid = layout.grid
    probes = [(0.0, 0.0)] + [
        (radius_m * math.cos(a), radius_m * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 8)
    ]
    return all(grid.is_free(x + px, y + py) for px, py in probes)


class World:
    """One simulated robot in one layout. Drive it with set_wheel_speeds(), advance it with step()."""

    def __init__(
        self,
        layout: Layout,
        profile: Profile,
        *,
        seed: int = 0,
        people: int | None = None,
        step_s: float = DEFAULT_STEP_S,
        command_timeout_s: float = 0.5,
        start_pose: Pose | None = None,
    ) -> None:
        import Box2D

        if not 0.001 <= step_s <= 0.1:
            raise PnavError(f"world step {step_s} s is out of range", "use a step in [0.001, 0.1] s")
        if seed < 0:
            raise PnavError(f"seed {seed} is negative", "use a seed >= 0")
        count = len(layout.people) if people is None else people
        if not 0 <= count <= MAX_PEOPLE:
            raise PnavError(f"people = {count} is out of range", f"use 0..{MAX_PEOPLE} people")
        self.layout = layout
        self.profile = profile
        self.body_spec: BodySpec = body_from_profile(profile)
        self.lidar: LidarSpec = lidar_from_profile(profile)
        self.camera: CameraSpec = camera_from_profile(profile)
        self.kinematics = self.body_spec.kinematics
        self.step_s = step_s
        self.command_timeout_s = command_timeout_s
        self.clock = ManualClock()
        self.steps = 0
        self.seed = seed
        streams = np.random.SeedSequence(seed).spawn(3)
        self._slip_rng = np.random.default_rng(streams[0])
        self._lidar_rng = np.random.default_rng(streams[1])
        people_rng = np.random.default_rng(streams[2])

        self.b2world = Box2D.b2World(gravity=(0.0, 0.0), doSleep=False)
        walls = self.b2world.CreateStaticBody(userData=WALLS)
        for x0, y0, x1, y1 in layout.segments:
            walls.CreateEdgeFixture(vertices=[(float(x0), float(y0)), (float(x1), float(y1))], friction=0.3)
        x, y, yaw = start_pose if start_pose is not None else layout.start_pose
        spec = self.body_spec
        self.robot = self.b2world.CreateDynamicBody(position=(x, y), angle=yaw, bullet=True)
        self.robot.CreatePolygonFixture(
            box=(spec.length_m / 2.0, spec.width_m / 2.0),
            density=spec.mass_kg / (spec.length_m * spec.width_m),
            friction=0.5,
        )
        self.robot.massData = Box2D.b2MassData(mass=spec.mass_kg, center=(0.0, 0.0), I=spec.yaw_inertia_kg_m2)

        specs = list(layout.people)
        while len(specs) < count:
            specs.append(self._random_walker(layout, people_rng))
        self._people: list[_Person] = []
        self._people_rng = people_rng
        for person_spec in specs[:count]:
            self.add_person(person_spec)

        self._wheel_rad_s = [0.0] * self.kinematics.wheel_count
        self._command_time_s = -math.inf
        self.odometry = Odometry()
        self.wall_contact_steps = 0  # steps in which the robot touched a wall (or a pillar, a rack)
        self.person_contact_steps = 0  # ... and in which it touched a person
        self.true_distance_m = 0.0

    def add_person(self, spec: PersonSpec) -> int:
        """A person joins the world now (the rig's obstacle fault: someone steps in front of the robot).
        Returns its index for remove_person."""
        if len(self._people) >= MAX_PEOPLE:
            raise PnavError(f"the world already holds {MAX_PEOPLE} people", "remove one first")
        body = self.b2world.CreateDynamicBody(position=spec.start, fixedRotation=True, userData=PERSON)
        body.CreateCircleFixture(
            radius=spec.radius_m,
            density=PERSON_MASS_KG / (math.pi * spec.radius_m**2),
            friction=0.3,
            groupIndex=PEOPLE_GROUP,
        )
        self._people.append(_Person(spec, body, self._people_rng, self.layout))
        return len(self._people) - 1

    def remove_person(self, index: int) -> None:
        """The person of add_person's index leaves the world (later indices move down by one)."""
        person = self._people.pop(index)
        self.b2world.DestroyBody(person.body)

    @staticmethod
    def _random_walker(layout: Layout, rng: np.random.Generator) -> PersonSpec:
        area = layout.walk_area or layout.grid.extent_m
        for _ in range(200):
            x, y = float(rng.uniform(area[0], area[2])), float(rng.uniform(area[1], area[3]))
            if _clear(layout, x, y, 0.3):
                return PersonSpec(start=(x, y), speed_m_s=float(rng.uniform(0.6, 1.2)), walk_area=area)
        raise PnavError(f"world {layout.name}: no free place for a person", "use fewer people")

    # Commands and time.
    @property
    def time_s(self) -> float:
        return self.clock.now_s()

    def set_wheel_speeds(self, wheel_rad_s: Sequence[float]) -> None:
        """Wheel speeds (rad/s at the wheel, profile [[motors]] order), held until command_timeout_s."""
        if len(wheel_rad_s) != self.kinematics.wheel_count:
            raise PnavError(
                f"{len(wheel_rad_s)} wheel speeds for a {self.kinematics.kind} body",
                f"give {self.kinematics.wheel_count}",
            )
        if not all(math.isfinite(value) for value in wheel_rad_s):
            raise PnavError(f"wheel speeds {list(wheel_rad_s)} are not finite", "give finite rad/s")
        limit = self.kinematics.max_wheel_rad_s
        self._wheel_rad_s = [min(max(float(value), -limit), limit) for value in wheel_rad_s]
        self._command_time_s = self.time_s

    def set_motor_rpm(self, motor_rpm: Sequence[float]) -> None:
        """The same command as motor shaft speeds (RPM before the gearbox), as the CiA 402 drives report."""
        self.set_wheel_speeds(self.kinematics.wheel_rad_s(motor_rpm))

    @property
    def wheel_rad_s(self) -> list[float]:
        """The wheel speeds in effect now (zero after a command timeout)."""
        if self.time_s - self._command_time_s > self.command_timeout_s:
            return [0.0] * self.kinematics.wheel_count
        return list(self._wheel_rad_s)

    def step(self, count: int = 1) -> None:
        for _ in range(count):
            self._step_once()

    def _step_once(self) -> None:
        dt = self.step_s
        wheel_twist = self.kinematics.twist(self.wheel_rad_s)
        moved = self.body_spec.slip.apply(wheel_twist, self._slip_rng)
        yaw = self.robot.angle
        cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
        self.robot.linearVelocity = (
            moved.linear_x_m_s * cos_yaw - moved.linear_y_m_s * sin_yaw,
            moved.linear_x_m_s * sin_yaw + moved.linear_y_m_s * cos_yaw,
        )
        self.robot.angularVelocity = moved.angular_z_rad_s
        robot_xy = (float(self.robot.position[0]), float(self.robot.position[1]))
        for person in self._people:
            person.steer(dt, robot_xy, self.body_spec.radius_m)
        before = self.robot.position.copy()
        self.b2world.Step(dt, 8, 3)
        after = self.robot.position
        self.true_distance_m += math.hypot(after[0] - before[0], after[1] - before[1])
        touching = {edge.other.userData for edge in self.robot.contacts if edge.contact.touching}
        self.wall_contact_steps += WALLS in touching
        self.person_contact_steps += PERSON in touching
        self.odometry.integrate(wheel_twist, dt)
        self.steps += 1
        self.clock.advance_s(dt)

    # State.
    @property
    def true_pose(self) -> Pose:
        x, y = self.robot.position
        return (float(x), float(y), wrap_angle(float(self.robot.angle)))

    def people_circles(self) -> FloatArray:
        """(C, 3) array of x_m, y_m, radius_m of the people now."""
        if not self._people:
            return np.zeros((0, 3))
        return np.array([(p.body.position[0], p.body.position[1], p.spec.radius_m) for p in self._people])

    def lidar_pose(self) -> Pose:
        x, y, yaw = self.true_pose
        mount = self.lidar.mount_x_m
        return (x + mount * math.cos(yaw), y + mount * math.sin(yaw), yaw)

    def camera_pose(self) -> Pose:
        return self.camera.pose(self.true_pose)

    def camera_frustum(self) -> list[tuple[float, float]]:
        return self.camera.frustum(self.true_pose)

    def camera_view(self, rays: int = 90) -> list[tuple[float, float]]:
        """What the camera sees of the floor now: its horizontal view out to range_m, cut short by walls
        and people (a polygon from the camera's position, for pictures; the locality checker's overlap
        uses the unoccluded frustum as the paper does)."""
        x, y, yaw = self.camera_pose()
        half = self.camera.fov_horizontal_rad / 2.0
        angles = np.linspace(yaw - half, yaw + half, max(2, rays))
        reach_m = self.camera.range_m / np.cos(angles - yaw)  # the frustum's far edge is a straight line
        hits = cast_numpy(
            (x, y), angles, self.layout.segments, self.people_circles(), float(reach_m.max()), one_sided=True
        )
        ranges = np.minimum(hits, reach_m)
        return [(x, y)] + [
            (x + r * math.cos(a), y + r * math.sin(a))
            for a, r in zip(angles.tolist(), ranges.tolist(), strict=True)
        ]

    # Sensors.
    def scan(self, *, beams: int | None = None, noise: bool = True, caster: str = "numpy") -> Scan:
        """A LiDAR scan now (sensor-frame ranges); beams overrides the profile's count."""
        count = self.lidar.beams if beams is None else beams
        if count < 1:
            raise PnavError(f"beams = {count}", "use at least 1 beam")
        x, y, yaw = self.lidar_pose()
        increment = 2.0 * math.pi / count
        angles = np.asarray(-math.pi + np.arange(count) * increment, dtype=np.float64)
        world_angles = angles + yaw
        if caster == "numpy":
            ranges = cast_numpy(
                (x, y),
                world_angles,
                self.layout.segments,
                self.people_circles(),
                self.lidar.range_max_m,
                one_sided=True,
            )
        elif caster == "box2d":
            ranges = cast_box2d(self.b2world, (x, y), world_angles, self.lidar.range_max_m, self.robot)
        else:
            raise PnavError(f"unknown ray caster {caster!r}", "use numpy or box2d")
        if noise:
            ranges = apply_noise(ranges, self.lidar, self._lidar_rng)
        else:
            ranges = np.where(ranges < self.lidar.range_min_m, np.inf, ranges)
        return Scan(
            self.time_s,
            -math.pi,
            increment,
            ranges,
            self.lidar.range_min_m,
            self.lidar.range_max_m,
            (x, y, yaw),
        )
