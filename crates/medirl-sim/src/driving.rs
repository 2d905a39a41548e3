//! A driver's session: a continuous drive of route segments between destinations, each
//! planned by the driver's MaxEnt policy ([`drivers::plan`]) and driven by the
//! controller ([`vehicle::follow`]). The simulator records each segment; the drivers'
//! check ([`crate::check`]) scores plans and drives without casting a ray.

use crate::config::SimConfig;
use crate::drivers::{self, DriverStyle, Plan};
use crate::rng::{mix, stream, uniform};
use crate::vehicle::{self, State};
use crate::world::features::Features;
use crate::world::generate::generate;
use crate::world::World;
use medirl_core::grid::thin_corners;
use medirl_core::Cell;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// How far before a plan's goal the driver hands over to the next plan (m).
pub const HANDOVER_M: f64 = 2.0;
/// A driver who sees obstacles keeps the cart's centre this far (m) from them: a corner
/// grazed by the body does not put the centre on it.
const CENTRE_CLEARANCE_M: f32 = 0.3;
/// How many times a driver who sees obstacles chooses again after a plan or drive that
/// touched one or strayed off the plan.
const RETRIES: usize = 5;
/// A driven cell this far (m) from every planned one has left the plan.
const STRAY_M: f64 = 1.0;

/// One log's world as `simulate` and `check-drivers` both build it: the log's seed, the
/// generated world, its cell features and the driver's hidden cost. One place, so the
/// check scores exactly the worlds the simulation drives.
pub struct LogWorld {
    pub seed: u64,
    pub world: World,
    pub features: Features,
    pub cost: Vec<f32>,
}

impl LogWorld {
    /// Log `index` of `config`, driven by `style`.
    pub fn new(config: &SimConfig, style: &DriverStyle, index: usize) -> Self {
        let seed = mix(config.seed ^ (index as u64).wrapping_mul(0x9e37_79b9));
        let world = generate(&config.world, seed);
        let features = Features::of(&world, config.world.cell_m);
        let cost = drivers::cost_map(&features, style);
        Self {
            seed,
            world,
            features,
            cost,
        }
    }

    /// The log's driving session: `style` drives the config's demonstrations in turn.
    pub fn session<'a>(&'a self, config: &SimConfig, style: &'a DriverStyle) -> Session<'a> {
        Session::new(
            &self.world,
            &self.features,
            &self.cost,
            style,
            config.recording.trajectory_length_m,
            self.seed,
        )
    }
}

/// The length of `waypoints` that ends `before_m` short of its end (at least 2 points).
fn handover_index(waypoints: &[[f64; 2]], before_m: f64) -> usize {
    let mut left = 0.0;
    for k in (1..waypoints.len()).rev() {
        let (a, b) = (waypoints[k - 1], waypoints[k]);
        left += (b[0] - a[0]).hypot(b[1] - a[1]);
        if left >= before_m {
            return k.max(2);
        }
    }
    waypoints.len()
}

/// One driven segment.
#[derive(Clone, Debug)]
pub struct Driven {
    pub start: (usize, usize),
    pub goal: (usize, usize),
    pub plan: Plan,
    /// The cart's states at [`vehicle::CONTROL_DT_S`], the start included.
    pub states: Vec<State>,
    /// Cells the cart's centre crossed until it first backed up (as `dataset build` ends a
    /// demonstration there), repeats removed, staircase corners dropped.
    pub demonstration_cells: Vec<(usize, usize)>,
}

/// A driver's drive through one world.
pub struct Session<'a> {
    world: &'a World,
    features: &'a Features,
    cost: &'a [f32],
    style: &'a DriverStyle,
    length_m: f64,
    rng: ChaCha8Rng,
    state: State,
    destination: [f64; 2],
    dist: Vec<f32>,
}

impl<'a> Session<'a> {
    /// Starts at a destination of `world`, segments of about `length_m`.
    pub fn new(
        world: &'a World,
        features: &'a Features,
        cost: &'a [f32],
        style: &'a DriverStyle,
        length_m: f64,
        seed: u64,
    ) -> Self {
        let mut rng = stream(seed, "drive");
        let state = start_state(world, features, &mut rng);
        let destination = pick_destination(world, &state, &mut rng);
        let dist = drivers::distance_to(
            features,
            cost,
            features.cell_of(destination[0], destination[1]),
        );
        Self {
            world,
            features,
            cost,
            style,
            length_m,
            rng,
            state,
            destination,
            dist,
        }
    }

    /// Where the cart is.
    pub fn state(&self) -> State {
        self.state
    }

    /// Plans and drives the next segment from the cart's state.
    pub fn next_segment(&mut self) -> Driven {
        let (features, length) = (self.features, self.length_m);
        let start = features.cell_of(self.state.x, self.state.y);
        let mut goal = drivers::route_goal(features, &self.dist, start, length);
        for attempt in 0..8 {
            if cell_distance_m(features, start, goal) >= 0.5 * length
                && (attempt == 0 || self.route_leads_ahead(start))
            {
                break;
            }
            // The destination is (nearly) reached: choose the next one, preferring one
            // whose route leaves ahead of the cart (a driver does not turn back at once).
            self.destination = pick_destination(self.world, &self.state, &mut self.rng);
            self.dist = drivers::distance_to(
                features,
                self.cost,
                features.cell_of(self.destination[0], self.destination[1]),
            );
            goal = drivers::route_goal(features, &self.dist, start, length);
        }
        // A driver who sees obstacles does not drive into one: where the sampled plan or
        // the drive along it would put the cart's centre on ground it cannot occupy, or the
        // drive strays off the plan, they choose again (a fresh plan from their policy), up
        // to [`RETRIES`] times, and keep the drive with the fewest such cells. Each try
        // plans over a window 6 m wider, for a way round that a narrower window cut off.
        let tries = if self.style.see_obstacles {
            1 + RETRIES
        } else {
            1
        };
        let mut best: Option<(usize, Driven)> = None;
        for attempt in 0..tries {
            let margin_m = drivers::PLAN_MARGIN_M * (1.0 + attempt as f64);
            let driven = self.drive(start, goal, margin_m);
            let faults = driven
                .plan
                .cells
                .iter()
                .chain(&driven.demonstration_cells)
                .filter(|&&(r, c)| !features.traversable[r * features.cols + c])
                .count()
                + strayed_cells(features, &driven);
            if best.as_ref().is_none_or(|(t, _)| faults < *t) {
                best = Some((faults, driven));
            }
            if faults == 0 {
                break;
            }
        }
        best.map(|(_, d)| d).expect("at least one try")
    }

    /// One plan from `start` to `goal` sampled from the driver's policy, and the drive
    /// along it; the plan's window reaches `margin_m` beyond start and goal.
    fn drive(&mut self, start: (usize, usize), goal: (usize, usize), margin_m: f64) -> Driven {
        let features = self.features;
        let plan = drivers::plan(
            features,
            self.cost,
            self.style,
            (start, goal),
            margin_m,
            &mut self.rng,
        );
        let mut waypoints =
            drivers::smoothed_waypoints(features, &plan.cells, self.style.smoothing_cells);
        // The driver plans the next piece before this one ends, so a turn at the handover
        // is planned, not forced on the cart by its heading.
        waypoints.truncate(handover_index(&waypoints, HANDOVER_M));
        let max_time = 4.0 * self.length_m / self.style.controller.speed_m_s + 10.0;
        let free = |x: f64, y: f64| {
            let (r, c) = features.cell_of(x, y);
            let i = r * features.cols + c;
            features.traversable[i] && features.clearance_m[i] >= CENTRE_CLEARANCE_M
        };
        let states = if self.style.see_obstacles {
            vehicle::follow_clear(
                &waypoints,
                self.state,
                &self.style.controller,
                max_time,
                &free,
            )
        } else {
            vehicle::follow(&waypoints, self.state, &self.style.controller, max_time)
        };
        let states = within_world(self.world, states);
        // As `dataset build` ends a demonstration where the vehicle backs up.
        let demonstration_cells = dedup_cells(
            states
                .iter()
                .take_while(|s| s.v_m_s >= 0.0)
                .map(|s| features.cell_of(s.x, s.y)),
        );
        Driven {
            start,
            goal,
            plan,
            states,
            demonstration_cells,
        }
    }

    /// Whether the route to the destination, 3 m on from `start`, lies within 90° of the
    /// cart's heading.
    fn route_leads_ahead(&self, start: (usize, usize)) -> bool {
        let ahead = drivers::route_goal(self.features, &self.dist, start, 3.0);
        let [x, y] = self.features.centre(ahead.0, ahead.1);
        let (dx, dy) = (x - self.state.x, y - self.state.y);
        dx * self.state.yaw.cos() + dy * self.state.yaw.sin() > 0.0
    }

    /// The next segment starts where `driven` ended, at `t_end_s` (the clock may have run
    /// past the cart's arrival while a scan window finished; the cart then stands).
    pub fn continue_after(&mut self, driven: &Driven, t_end_s: f64) {
        let end = *driven
            .states
            .last()
            .expect("follow returns the start state at least");
        self.state = State {
            t_s: t_end_s,
            ..end
        };
        if t_end_s > end.t_s {
            self.state.v_m_s = 0.0;
        }
    }
}

/// Cells the cart's centre crossed more than [`STRAY_M`] from every planned cell, backing
/// up included: where the controller lost the plan (a manoeuvre that looped off it), which
/// a driver does not do.
fn strayed_cells(features: &Features, driven: &Driven) -> usize {
    dedup_cells(driven.states.iter().map(|s| features.cell_of(s.x, s.y)))
        .iter()
        .filter(|&&d| {
            driven
                .plan
                .cells
                .iter()
                .all(|&p| cell_distance_m(features, d, p) > STRAY_M)
        })
        .count()
}

/// Mean distance from each driven cell to the nearest planned one (m).
pub fn deviation_sum_m(features: &Features, driven: &Driven) -> f64 {
    driven
        .demonstration_cells
        .iter()
        .map(|&d| {
            driven
                .plan
                .cells
                .iter()
                .map(|&p| cell_distance_m(features, d, p))
                .fold(f64::INFINITY, f64::min)
        })
        .filter(|d| d.is_finite())
        .sum::<f64>()
}

fn cell_distance_m(f: &Features, a: (usize, usize), b: (usize, usize)) -> f64 {
    let (pa, pb) = (f.centre(a.0, a.1), f.centre(b.0, b.1));
    (pa[0] - pb[0]).hypot(pa[1] - pb[1])
}

/// The cells crossed, repeats removed and the corner of every staircase step dropped (the
/// diagonal move the MDP takes; [`thin_corners`]), as `dataset build` discretises a path.
fn dedup_cells(cells: impl Iterator<Item = (usize, usize)>) -> Vec<(usize, usize)> {
    let mut out: Vec<Cell> = Vec::new();
    for (r, c) in cells {
        let c = Cell::new(r, c);
        if out.last() != Some(&c) {
            out.push(c);
        }
    }
    thin_corners(&out)
        .into_iter()
        .map(|c| (c.row, c.col))
        .collect()
}

/// A traversable destination cell to start at, heading along a random direction.
fn start_state<R: Rng>(world: &World, features: &Features, rng: &mut R) -> State {
    for _ in 0..1000 {
        let [x, y] = world.destinations[rng.random_range(0..world.destinations.len())];
        let (r, c) = features.cell_of(x, y);
        if features.traversable[r * features.cols + c] {
            return State {
                t_s: 0.0,
                x,
                y,
                yaw: uniform(rng, -std::f64::consts::PI, std::f64::consts::PI),
                v_m_s: 0.0,
            };
        }
    }
    let [x, y] = world.destinations[0];
    State {
        t_s: 0.0,
        x,
        y,
        yaw: 0.0,
        v_m_s: 0.0,
    }
}

/// A destination at least 25 m away, preferably ahead of the cart.
fn pick_destination<R: Rng>(world: &World, s: &State, rng: &mut R) -> [f64; 2] {
    let mut fallback = world.destinations[0];
    for attempt in 0..200 {
        let d = world.destinations[rng.random_range(0..world.destinations.len())];
        let (dx, dy) = (d[0] - s.x, d[1] - s.y);
        let far = dx.hypot(dy) >= 25.0;
        let ahead = dx * s.yaw.cos() + dy * s.yaw.sin() > 0.0;
        if far {
            fallback = d;
            if ahead || attempt > 100 {
                return d;
            }
        }
    }
    fallback
}

/// The cart's states up to the first that would put its body (half its length from the
/// reference point) outside the world: a back-up manoeuvre near the edge must not drive the
/// cart off the map, where the scene has no ground and the ground truth no cells.
fn within_world(world: &World, states: Vec<State>) -> Vec<State> {
    let margin = 0.5 * vehicle::CART_LENGTH_M;
    let inside = |s: &State| {
        s.x >= margin
            && s.y >= margin
            && s.x <= world.width_m - margin
            && s.y <= world.height_m - margin
    };
    let keep = states
        .iter()
        .skip(1)
        .position(|s| !inside(s))
        .map_or(states.len(), |i| i + 1);
    let mut states = states;
    states.truncate(keep);
    states
}
