//! The predefined baseline's route (paper Sec. V): a fixed shortest tour over every
//! location from the robot's start, expanded into moves between adjacent locations.

use sarp_world::SearchMap;

/// A fixed shortest tour from `start` over every location (exact for up to 13 locations,
/// nearest neighbour beyond), expanded into moves between adjacent locations.
pub fn predefined_route<M: SearchMap>(map: &M, start: usize) -> Vec<usize> {
    let n = map.len();
    let order = if n <= 13 {
        held_karp(map, start)
    } else {
        let mut seen = vec![false; n];
        seen[start] = true;
        let mut order = vec![start];
        let mut at = start;
        for _ in 1..n {
            let next = (0..n)
                .filter(|&j| !seen[j])
                .min_by(|&a, &b| map.distance_m(at, a).total_cmp(&map.distance_m(at, b)));
            let Some(next) = next else { break };
            seen[next] = true;
            order.push(next);
            at = next;
        }
        order
    };
    let mut route = Vec::new();
    for leg in order.windows(2) {
        route.extend(hops(map, leg[0], leg[1]));
    }
    route
}

fn held_karp<M: SearchMap>(map: &M, start: usize) -> Vec<usize> {
    let n = map.len();
    let full = 1usize << n;
    let mut cost = vec![f64::INFINITY; full * n];
    let mut parent = vec![usize::MAX; full * n];
    cost[(1 << start) * n + start] = 0.0;
    for mask in 0..full {
        if mask & (1 << start) == 0 {
            continue;
        }
        for last in 0..n {
            let c = cost[mask * n + last];
            if !c.is_finite() {
                continue;
            }
            for next in 0..n {
                if mask & (1 << next) != 0 {
                    continue;
                }
                let m2 = mask | (1 << next);
                let c2 = c + map.distance_m(last, next);
                if c2 < cost[m2 * n + next] {
                    cost[m2 * n + next] = c2;
                    parent[m2 * n + next] = last;
                }
            }
        }
    }
    let mask = full - 1;
    let mut last = (0..n)
        .min_by(|&a, &b| cost[mask * n + a].total_cmp(&cost[mask * n + b]))
        .unwrap_or(start);
    let mut order = vec![last];
    let mut m = mask;
    while last != start {
        let p = parent[m * n + last];
        if p == usize::MAX {
            break;
        }
        m &= !(1 << last);
        last = p;
        order.push(last);
    }
    order.reverse();
    order
}

/// The locations after `a` on a shortest path of adjacent moves to `b` (Dijkstra).
/// The metres a robot drives from `from` to every location, moving between adjacent locations
/// only (infinite where it cannot get).
pub fn travel_m<M: SearchMap>(map: &M, from: usize) -> Vec<f64> {
    shortest_paths(map, from).0
}

fn hops<M: SearchMap>(map: &M, a: usize, b: usize) -> Vec<usize> {
    let (_, prev) = shortest_paths(map, a);
    let mut path = Vec::new();
    let mut at = b;
    while at != a {
        if prev[at] == usize::MAX {
            return Vec::new();
        }
        path.push(at);
        at = prev[at];
    }
    path.reverse();
    path
}

/// Dijkstra over the adjacency of `map` from `a`: every location's path length in metres and
/// its predecessor on a shortest path (`usize::MAX` for `a` and what cannot be reached).
fn shortest_paths<M: SearchMap>(map: &M, a: usize) -> (Vec<f64>, Vec<usize>) {
    let n = map.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut done = vec![false; n];
    dist[a] = 0.0;
    for _ in 0..n {
        let Some(u) = (0..n)
            .filter(|&i| !done[i] && dist[i].is_finite())
            .min_by(|&x, &y| dist[x].total_cmp(&dist[y]))
        else {
            break;
        };
        done[u] = true;
        for v in map.neighbours(u) {
            let d = dist[u] + map.distance_m(u, v);
            if d < dist[v] {
                dist[v] = d;
                prev[v] = u;
            }
        }
    }
    (dist, prev)
}
