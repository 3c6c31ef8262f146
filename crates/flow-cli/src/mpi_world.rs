//! `spikeflow train` under `mpirun` (the `mpi` feature): MPI's world communicator as the
//! training run's [`Collective`], and a failed rank taking the whole job down with it.

use flow_net::parallel::Collective;
use mpi::datatype::PartitionMut;
use mpi::traits::{Communicator, CommunicatorCollectives, Equivalence};

/// The processes `mpirun` started.
pub struct World(mpi::topology::SimpleCommunicator);

impl Collective for World {
    fn rank(&self) -> usize {
        self.0.rank() as usize
    }
    fn ranks(&self) -> usize {
        self.0.size() as usize
    }
    fn all_gather_f32(&self, local: &[f32], counts: &[usize]) -> flow_net::Result<Vec<f32>> {
        gather(&self.0, local, counts)
    }
    fn all_gather_f64(&self, local: &[f64], counts: &[usize]) -> flow_net::Result<Vec<f64>> {
        gather(&self.0, local, counts)
    }
}

/// `MPI_Allgatherv` of `local` (this rank's `counts[rank]` values).
fn gather<T: Equivalence + Default + Clone>(
    comm: &mpi::topology::SimpleCommunicator,
    local: &[T],
    counts: &[usize],
) -> flow_net::Result<Vec<T>> {
    let bad = |why: String| flow_net::Error::Data(format!("gradient exchange: {why}"));
    let rank = comm.rank() as usize;
    if counts.len() != comm.size() as usize || counts.get(rank) != Some(&local.len()) {
        return Err(bad(format!(
            "rank {rank} sends {} values, the counts say {counts:?}",
            local.len()
        )));
    }
    let to_count =
        |n: usize| i32::try_from(n).map_err(|_| bad(format!("{n} values exceed MPI's count")));
    let sizes: Vec<i32> = counts
        .iter()
        .map(|&n| to_count(n))
        .collect::<Result<_, _>>()?;
    let mut displs = Vec::with_capacity(sizes.len());
    let mut at = 0usize;
    for &n in counts {
        displs.push(to_count(at)?);
        at += n;
    }
    let mut out = vec![T::default(); at];
    let mut part = PartitionMut::new(&mut out[..], &sizes[..], &displs[..]);
    comm.all_gather_varcount_into(local, &mut part);
    Ok(out)
}

/// Runs `spikeflow train` as one rank of the job. An error on any rank ends the job
/// (`MPI_Abort`), so the others do not wait for it in the next exchange.
pub fn train(a: crate::net::TrainArgs) -> anyhow::Result<()> {
    let Some((universe, _)) = mpi::initialize_with_threading(mpi::Threading::Funneled) else {
        anyhow::bail!("MPI was initialised twice");
    };
    let world = World(universe.world());
    match crate::net::train(a, &world) {
        Ok(()) => Ok(()),
        Err(e) if world.ranks() > 1 => {
            eprintln!("Error on rank {} of {}: {e:#}", world.rank(), world.ranks());
            world.0.abort(1)
        }
        Err(e) => Err(e),
    }
}
