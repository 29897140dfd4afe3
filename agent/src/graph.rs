//! The communication graph: undirected, weighted (a_ij = a_ji > 0 on an edge, a_ii = 0), and
//! connected (Assumption 3).

/// An undirected weighted graph on players 0..N.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    adjacency: Vec<Vec<(usize, f64)>>,
}

impl Graph {
    /// Builds the graph from zero-based edges `(i, j, a_ij)`. Fails on a duplicated edge.
    pub fn new(players: usize, edges: &[(usize, usize, f64)]) -> Result<Graph, String> {
        let mut adjacency = vec![Vec::new(); players];
        for &(i, j, a) in edges {
            if adjacency[i].iter().any(|&(k, _)| k == j) {
                return Err(format!("the edge between players {} and {} is listed twice", i + 1, j + 1));
            }
            adjacency[i].push((j, a));
            adjacency[j].push((i, a));
        }
        for row in &mut adjacency {
            row.sort_by_key(|&(k, _)| k);
        }
        Ok(Graph { adjacency })
    }

    /// The undirected ring 1-2-...-N-1 with unit weights (the default graph of the docs).
    pub fn ring(players: usize) -> Graph {
        let edges: Vec<_> = (0..players).map(|i| (i, (i + 1) % players, 1.0)).collect();
        Graph::new(players, &edges).expect("a ring has no duplicated edge for N >= 3")
    }

    pub fn players(&self) -> usize {
        self.adjacency.len()
    }

    /// Neighbours of `i` with their weights a_ij, in increasing order of j.
    pub fn neighbours(&self, i: usize) -> &[(usize, f64)] {
        &self.adjacency[i]
    }

    /// a_ij (0 when i and j are not linked).
    pub fn weight(&self, i: usize, j: usize) -> f64 {
        self.adjacency[i].iter().find(|&&(k, _)| k == j).map_or(0.0, |&(_, a)| a)
    }

    /// The first player that cannot be reached from player 0, if any.
    pub fn unreachable_from_first(&self) -> Option<usize> {
        let n = self.players();
        let mut seen = vec![false; n];
        let mut stack = vec![0usize];
        seen[0] = true;
        while let Some(i) = stack.pop() {
            for &(j, _) in &self.adjacency[i] {
                if !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        seen.iter().position(|s| !s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_is_connected_and_symmetric() {
        let g = Graph::ring(5);
        assert_eq!(g.unreachable_from_first(), None);
        assert_eq!(g.neighbours(0), &[(1, 1.0), (4, 1.0)]);
        assert_eq!(g.weight(2, 3), g.weight(3, 2));
        assert_eq!(g.weight(0, 2), 0.0);
    }

    #[test]
    fn disconnected_and_duplicated() {
        let g = Graph::new(4, &[(0, 1, 1.0), (2, 3, 1.0)]).unwrap();
        assert_eq!(g.unreachable_from_first(), Some(2));
        assert!(Graph::new(3, &[(0, 1, 1.0), (1, 0, 2.0)]).is_err());
    }
}
