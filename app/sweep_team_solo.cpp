// join_sweep_team() of a build without MPI (MAS_WITH_MPI off, or no MPI found).
#include "app/sweep_team.hpp"

#include <stdexcept>

namespace mas {

std::unique_ptr<SweepTeam> join_sweep_team() {
  if (launched_by_mpi())
    throw std::runtime_error(
        "sweep: started by an MPI launcher, but this mas was built without MPI; rebuild with "
        "libopenmpi-dev installed (CMake option MAS_WITH_MPI), or run it without mpirun");
  return solo_team();
}

}  // namespace mas
