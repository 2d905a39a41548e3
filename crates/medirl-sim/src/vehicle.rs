//! The GEM-like cart (2.6 × 1.4 m, 2.2 m tall) and the kinematic controller a driver
//! steers it with: pure pursuit under curvature, steering-rate, speed and acceleration
//! limits. Its smoothing is why demonstrations are not exact samples of the grid MDP.

use crate::pose::{wrap, Pose3};
use crate::world::World;
use serde::Serialize;

pub const CART_LENGTH_M: f64 = 2.6;
pub const CART_WIDTH_M: f64 = 1.4;
/// A golf cart turns no tighter than this.
pub const MIN_TURN_RADIUS_M: f64 = 2.75;
pub const MAX_ACCEL_M_S2: f64 = 1.0;
pub const MAX_DECEL_M_S2: f64 = 1.5;
pub const MAX_LATERAL_ACCEL_M_S2: f64 = 1.2;
/// Backing up starts when the path lies more than this far off the heading…
const REVERSE_ABOVE_RAD: f64 = 1.75;
/// …and ends once it lies within this.
const FORWARD_BELOW_RAD: f64 = 0.6;
const REVERSE_SPEED_M_S: f64 = 0.8;
/// Control and integration step.
pub const CONTROL_DT_S: f64 = 0.01;

/// The cart's planar state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct State {
    pub t_s: f64,
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
    pub v_m_s: f64,
}

/// A driver's way of steering.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Controller {
    pub speed_m_s: f64,
    pub lookahead_m: f64,
    /// Largest change of curvature per metre driven (1/m²): low values steer smoothly.
    pub steer_rate: f64,
}

/// How far ahead (m) a driver checks that the cart's centre stays on ground it can occupy.
const LOOK_CLEAR_M: f64 = 3.0;

/// How far behind (backing up) or ahead (pulling forward in a many-point turn) a driver
/// who sees obstacles checks the arc they are on (m): more than the 0.2 m they need to
/// stop from the manoeuvring speed.
const TURN_CLEAR_M: f64 = 1.0;

/// A cart that passes a path's end this close to it (m) has arrived: a driver who misses
/// the handover point by half a metre drives on into the next plan, they do not turn round
/// to reach it.
pub const END_PASSED_WITHIN_M: f64 = 1.0;

/// How far (m) a driver who faces something they cannot steer round backs out before
/// trying again, and how many times they do so on one path before keeping to it.
const BACK_OUT_M: f64 = 1.5;
const MAX_BACK_OUTS: usize = 3;

/// Which way the cart is being driven.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Gear {
    /// Following the path.
    Forward,
    /// Backing up on opposite lock until the path lies ahead.
    Reverse,
    /// Pulling forward on full lock towards the path, where backing up further would hit
    /// something.
    PullForward,
    /// Backing out straight (this many metres more) from something ahead that no arc
    /// clears.
    BackOut(f64),
}

/// Drives along `path` from `start` until within 0.3 m of its end, past its end within
/// [`END_PASSED_WITHIN_M`] of it, or `max_time_s` has passed; returns every state at
/// [`CONTROL_DT_S`], the start included.
pub fn follow(path: &[[f64; 2]], start: State, c: &Controller, max_time_s: f64) -> Vec<State> {
    follow_clear(path, start, c, max_time_s, &|_, _| true)
}

/// [`follow`] by a driver who sees what they would hit: when the arc [`LOOK_CLEAR_M`]
/// ahead would put the cart's centre where `free(x, y)` fails, they steer at once (no
/// steering-rate limit, within the turning circle) onto the curvature nearest the one
/// they wanted that keeps it clear, or failing that one clear over their stopping distance;
/// where none does they stop and back out [`BACK_OUT_M`] straight (up to
/// [`MAX_BACK_OUTS`] times a path, then they keep to it). Backing up in a three-point turn
/// they check [`TURN_CLEAR_M`] behind, and where something is there pull forward on full
/// lock towards the path, then back up again (a many-point turn).
pub fn follow_clear(
    path: &[[f64; 2]],
    start: State,
    c: &Controller,
    max_time_s: f64,
    free: &dyn Fn(f64, f64) -> bool,
) -> Vec<State> {
    let mut states = vec![start];
    if path.is_empty() {
        return states;
    }
    let goal = path[path.len() - 1];
    // The direction the path arrives at its end in: the cart has passed the end once it is
    // beyond the line through the end across it.
    let arrival = path
        .iter()
        .rev()
        .find(|p| (goal[0] - p[0]).hypot(goal[1] - p[1]) > 1e-9)
        .map(|p| {
            let (dx, dy) = (goal[0] - p[0], goal[1] - p[1]);
            let n = dx.hypot(dy);
            [dx / n, dy / n]
        });
    let mut s = start;
    let mut curvature = 0.0f64;
    let mut near = 0usize;
    let mut gear = Gear::Forward;
    let mut back_outs = 0;
    let mut blocked_ahead = false;
    let max_k = 1.0 / MIN_TURN_RADIUS_M;
    while s.t_s - start.t_s < max_time_s {
        let to_goal = (goal[0] - s.x).hypot(goal[1] - s.y);
        let passed = arrival.is_some_and(|[ax, ay]| {
            near + 2 >= path.len()
                && to_goal < END_PASSED_WITHIN_M
                && (s.x - goal[0]) * ax + (s.y - goal[1]) * ay >= 0.0
        });
        if to_goal < 0.3 || passed {
            break;
        }
        // Progress along the path only moves forward, so loops in it are driven in order.
        let window = (near + 12).min(path.len());
        near = (near..window)
            .min_by(|&a, &b| dist(path[a], s).total_cmp(&dist(path[b], s)))
            .unwrap_or(near);
        let target = (near..path.len())
            .find(|&k| dist(path[k], s) >= c.lookahead_m)
            .unwrap_or(path.len() - 1);
        let p = path[target];
        let alpha = wrap((p[1] - s.y).atan2(p[0] - s.x) - s.yaw);
        // The arc of curvature k over `length` metres forwards (`dir` 1) or backwards
        // (−1), sampled every 0.25 m (chord directions at half the turn so far): whether
        // it keeps the cart's centre where `free` holds.
        let arc_clear = |k: f64, dir: f64, length: f64| {
            let samples = (length / 0.25).round().max(1.0) as u32;
            (1..=samples).all(|i| {
                let d = dir * length * f64::from(i) / f64::from(samples);
                let heading = s.yaw + k * d / 2.0;
                free(s.x + d * heading.cos(), s.y + d * heading.sin())
            })
        };
        // A driver whose path lies behind does not loop round at full lock: they stop,
        // back up on opposite lock until the path is roughly ahead, then drive on (a
        // three-point turn). Where something is behind, they pull forward on full lock
        // towards the path and back up again (a many-point turn).
        gear = match gear {
            Gear::BackOut(left) if left <= 0.0 || !arc_clear(curvature, -1.0, TURN_CLEAR_M) => {
                Gear::Forward
            }
            Gear::BackOut(left) => Gear::BackOut(left + s.v_m_s.min(0.0) * CONTROL_DT_S),
            Gear::Forward if blocked_ahead && s.v_m_s.abs() < 0.05 => {
                back_outs += 1;
                Gear::BackOut(BACK_OUT_M)
            }
            Gear::Forward if alpha.abs() > REVERSE_ABOVE_RAD && s.v_m_s.abs() < 0.2 => {
                Gear::Reverse
            }
            Gear::Reverse | Gear::PullForward if alpha.abs() < FORWARD_BELOW_RAD => Gear::Forward,
            Gear::Reverse if !arc_clear(-alpha.signum() * max_k, -1.0, TURN_CLEAR_M) => {
                Gear::PullForward
            }
            Gear::PullForward if !arc_clear(alpha.signum() * max_k, 1.0, TURN_CLEAR_M) => {
                Gear::Reverse
            }
            g => g,
        };
        let ld = dist(p, s).max(0.3);
        let wanted = match gear {
            Gear::Reverse => -alpha.signum() * max_k,
            Gear::PullForward => alpha.signum() * max_k,
            Gear::Forward => (2.0 * alpha.sin() / ld).clamp(-max_k, max_k),
            Gear::BackOut(_) => 0.0,
        };
        let step = c.steer_rate * s.v_m_s.abs().max(0.3) * CONTROL_DT_S;
        curvature += (wanted - curvature).clamp(-step, step);
        // Where no arc clears the look-ahead, one that clears the stopping distance (and
        // half a metre) will do; where none does either, they stop and back out.
        blocked_ahead = false;
        if gear == Gear::Forward && !arc_clear(curvature, 1.0, LOOK_CLEAR_M) {
            let clearing = |length: f64| {
                (0..=16)
                    .map(|i| -max_k + 2.0 * max_k * f64::from(i) / 16.0)
                    .filter(|&k| arc_clear(k, 1.0, length))
                    .min_by(|a, b| (a - wanted).abs().total_cmp(&(b - wanted).abs()))
            };
            let stopping_m = s.v_m_s * s.v_m_s / (2.0 * MAX_DECEL_M_S2) + 0.5;
            match clearing(LOOK_CLEAR_M).or_else(|| clearing(stopping_m.min(LOOK_CLEAR_M))) {
                Some(k) => curvature = k,
                None => blocked_ahead = back_outs < MAX_BACK_OUTS,
            }
        }
        let remaining: f64 = dist(path[near], s)
            + path[near..]
                .windows(2)
                .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
                .sum::<f64>();
        let v_target = if matches!(gear, Gear::Reverse | Gear::BackOut(_)) {
            -REVERSE_SPEED_M_S
        } else if gear == Gear::PullForward {
            REVERSE_SPEED_M_S
        } else if blocked_ahead || alpha.abs() > REVERSE_ABOVE_RAD {
            0.0 // brake first
        } else {
            c.speed_m_s
                .min((MAX_LATERAL_ACCEL_M_S2 / curvature.abs().max(1e-6)).sqrt())
                .min((2.0 * MAX_DECEL_M_S2 * remaining).sqrt() + 0.2)
        };
        let dv = (v_target - s.v_m_s).clamp(
            -MAX_DECEL_M_S2 * CONTROL_DT_S,
            MAX_ACCEL_M_S2 * CONTROL_DT_S,
        );
        s.v_m_s += dv;
        s.x += s.v_m_s * s.yaw.cos() * CONTROL_DT_S;
        s.y += s.v_m_s * s.yaw.sin() * CONTROL_DT_S;
        s.yaw = wrap(s.yaw + s.v_m_s * curvature * CONTROL_DT_S);
        s.t_s += CONTROL_DT_S;
        states.push(s);
    }
    states
}

fn dist(p: [f64; 2], s: State) -> f64 {
    (p[0] - s.x).hypot(p[1] - s.y)
}

/// The cart's 3-D pose on the ground: height under its centre, pitch and roll from the
/// ground under its axles and sides (the smooth structure, not per-cell roughness).
pub fn pose_on_ground(world: &World, s: &State) -> Pose3 {
    let h = |x: f64, y: f64| world.structure.at(x, y, 0.0) as f64;
    let (sy, cy) = s.yaw.sin_cos();
    let half_base = 0.9;
    let half_track = 0.6;
    let front = h(s.x + cy * half_base, s.y + sy * half_base);
    let rear = h(s.x - cy * half_base, s.y - sy * half_base);
    let left = h(s.x - sy * half_track, s.y + cy * half_track);
    let right = h(s.x + sy * half_track, s.y - cy * half_track);
    // ROS pitch is positive nose-down; roll positive with the left side up.
    let pitch = -((front - rear) / (2.0 * half_base)).atan();
    let roll = ((left - right) / (2.0 * half_track)).atan();
    Pose3::new(
        [s.x, s.y, (front + rear + left + right) / 4.0],
        roll,
        pitch,
        s.yaw,
    )
}

/// True base_link poses sampled at [`CONTROL_DT_S`], interpolated between.
#[derive(Clone, Debug)]
pub struct Track {
    pub t0_s: f64,
    pub poses: Vec<Pose3>,
}

impl Track {
    /// The pose at `t_s`, held at the ends.
    pub fn at(&self, t_s: f64) -> Pose3 {
        let u = ((t_s - self.t0_s) / CONTROL_DT_S).max(0.0);
        let i = (u.floor() as usize).min(self.poses.len().saturating_sub(1));
        let j = (i + 1).min(self.poses.len() - 1);
        Pose3::lerp(&self.poses[i], &self.poses[j], (u - i as f64).min(1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n + 1` points along +x from the origin, 0.25 m apart.
    fn along_x(n: usize) -> Vec<[f64; 2]> {
        (0..=n).map(|k| [k as f64 * 0.25, 0.0]).collect()
    }

    /// The cart at (x, y) facing +x at `v_m_s`, at time 0.
    fn heading_x(x: f64, y: f64, v_m_s: f64) -> State {
        State {
            t_s: 0.0,
            x,
            y,
            yaw: 0.0,
            v_m_s,
        }
    }

    fn driver(speed_m_s: f64, lookahead_m: f64, steer_rate: f64) -> Controller {
        Controller {
            speed_m_s,
            lookahead_m,
            steer_rate,
        }
    }

    #[test]
    fn a_driver_who_sees_an_obstacle_ahead_steers_off_the_path_at_once() {
        // Moving at 2.5 m/s along y = 0 towards a 0.3 m post 1.4 m ahead: within the
        // first tenth of a second the seeing driver has turned off the line, the blind one
        // holds it. (The swerve is the least that clears the arc 3 m ahead, decided anew
        // every step; it keeps the cart's centre off most corners, not all of them.)
        let path = along_x(48);
        let start = heading_x(4.6, 0.0, 2.5);
        let c = driver(2.5, 0.8, 1.5);
        let post = |x: f64, y: f64| (x - 6.0).abs() <= 0.15 && y.abs() <= 0.15;
        let blind = follow(&path, start, &c, 0.1);
        assert!(blind.iter().all(|s| s.yaw == 0.0 && s.y == 0.0));
        let seeing = follow_clear(&path, start, &c, 0.1, &|x, y| !post(x, y));
        let end = seeing.last().unwrap();
        assert!(end.yaw.abs() > 0.01 && end.y.abs() > 1e-4, "{end:?}");
        // With nothing in the way it drives exactly as the blind driver.
        let free = follow_clear(&path, start, &c, 0.1, &|_, _| true);
        assert_eq!(free, blind);
    }

    #[test]
    fn the_cart_reaches_the_end_of_a_straight_path_within_its_limits() {
        let path = along_x(40);
        let start = heading_x(0.0, 0.0, 0.0);
        let c = driver(2.5, 2.0, 0.5);
        let states = follow(&path, start, &c, 30.0);
        let end = states.last().unwrap();
        assert!((end.x - 10.0).abs() < 0.35 && end.y.abs() < 0.05, "{end:?}");
        assert!(states.iter().all(|s| s.v_m_s <= 2.5 + 1e-9));
    }

    /// A 10 m path straight behind a cart standing at the origin facing +x.
    fn behind_the_cart() -> (Vec<[f64; 2]>, State, Controller) {
        let path = (0..=40).map(|k| [-(k as f64) * 0.25, 0.0]).collect();
        let start = heading_x(0.0, 0.0, 0.0);
        let c = driver(2.5, 2.0, 1.0);
        (path, start, c)
    }

    #[test]
    fn a_path_behind_the_cart_is_reached_by_backing_up_not_by_a_wide_loop() {
        let (path, start, c) = behind_the_cart();
        let states = follow(&path, start, &c, 60.0);
        assert!(states.iter().any(|s| s.v_m_s < 0.0), "it reversed");
        let widest = states.iter().map(|s| s.y.abs()).fold(0.0, f64::max);
        assert!(widest < 2.0 * MIN_TURN_RADIUS_M, "strayed {widest} m");
        let end = states.last().unwrap();
        assert!((end.x + 10.0).hypot(end.y) < 0.35, "{end:?}");
    }

    #[test]
    fn a_driver_who_sees_something_behind_pulls_forward_instead_of_backing_into_it() {
        // The backing-up manoeuvre above, with a post where the blind driver backs up: the
        // seeing driver stops short of it, pulls forward on full lock and backs up again
        // (a many-point turn), never putting the cart's centre within the post's 0.3 m
        // square, and still reaches the path's end.
        let (path, start, c) = behind_the_cart();
        let blind = follow(&path, start, &c, 60.0);
        let backed = blind
            .iter()
            .filter(|s| s.v_m_s < -0.5)
            .nth(100)
            .expect("the blind driver backs up for a second");
        let post = |x: f64, y: f64| (x - backed.x).abs() <= 0.3 && (y - backed.y).abs() <= 0.3;
        let seeing = follow_clear(&path, start, &c, 60.0, &|x, y| !post(x, y));
        assert!(
            seeing.iter().all(|s| !post(s.x, s.y)),
            "backed into the post"
        );
        assert!(
            seeing
                .windows(2)
                .any(|w| w[0].v_m_s < 0.0 && w[1].v_m_s > w[0].v_m_s)
                && seeing
                    .iter()
                    .skip_while(|s| s.v_m_s >= 0.0)
                    .any(|s| s.v_m_s > 0.1),
            "pulled forward after backing up"
        );
        let end = seeing.last().unwrap();
        assert!((end.x + 10.0).hypot(end.y) < 0.35, "{end:?}");
    }

    #[test]
    fn a_cart_that_passes_its_path_end_half_a_metre_off_drives_on_instead_of_turning_back() {
        // Half a metre off a straight 10 m path, steering too gently to close the gap: the
        // cart passes the end 0.4–0.5 m to its side. It stops there (within
        // END_PASSED_WITHIN_M, beyond the end), never backing up to reach it.
        let path = along_x(40);
        let start = heading_x(0.0, 0.5, 2.0);
        let c = driver(2.0, 1.0, 0.01);
        let states = follow(&path, start, &c, 30.0);
        let end = states.last().unwrap();
        let off = (end.x - 10.0).hypot(end.y);
        assert!(
            end.x >= 10.0 && (0.3..END_PASSED_WITHIN_M).contains(&off),
            "{end:?}"
        );
        assert!(states.iter().all(|s| s.v_m_s >= 0.0), "backed up");
    }

    #[test]
    fn a_driver_who_cannot_steer_round_a_wall_ahead_stops_short_and_backs_out() {
        // A 10 m wide wall across the path 6 m ahead of a cart at 2.5 m/s: no arc clears
        // it. The blind driver drives into it; the seeing one stops short, backs out
        // (MAX_BACK_OUTS times), and keeps its centre off the wall meanwhile.
        let path = along_x(48);
        let start = heading_x(0.0, 0.0, 2.5);
        let c = driver(2.5, 0.8, 1.5);
        let wall = |x: f64, y: f64| (6.0..=6.5).contains(&x) && y.abs() <= 5.0;
        let blind = follow(&path, start, &c, 10.0);
        assert!(blind.iter().any(|s| wall(s.x, s.y)));
        let seeing = follow_clear(&path, start, &c, 60.0, &|x, y| !wall(x, y));
        let hit = seeing
            .iter()
            .position(|s| wall(s.x, s.y))
            .unwrap_or(seeing.len());
        let backing_ups = seeing[..hit]
            .windows(2)
            .filter(|w| w[0].v_m_s >= 0.0 && w[1].v_m_s < 0.0)
            .count();
        assert_eq!(backing_ups, MAX_BACK_OUTS);
        assert!(seeing[..hit].iter().all(|s| s.x < 6.0), "reached the wall");
    }

    #[test]
    fn a_right_angle_is_driven_no_tighter_than_the_turning_radius() {
        let mut path = along_x(40);
        path.extend((1..=40).map(|k| [10.0, k as f64 * 0.25]));
        let start = heading_x(0.0, 0.0, 0.0);
        let c = driver(3.0, 2.0, 2.0);
        let states = follow(&path, start, &c, 60.0);
        for w in states.windows(2) {
            let ds = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
            if ds > 1e-6 {
                assert!(wrap(w[1].yaw - w[0].yaw).abs() / ds <= 1.0 / MIN_TURN_RADIUS_M + 1e-6);
            }
        }
        let end = states.last().unwrap();
        assert!((end.x - 10.0).hypot(end.y - 10.0) < 0.35, "{end:?}");
    }
}
