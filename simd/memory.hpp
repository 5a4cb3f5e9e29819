#pragma once
// The machine's memory, for refusing before allocating what cannot fit: an arena zeroes
// every block it allocates, so a block larger than memory would not fail cleanly (the
// kernel kills the process) but must be refused by name first.

#include <cstdint>

namespace mas::simd {

// Bytes of physical memory (sysconf), or 0 where the system does not say.
uint64_t physical_memory_bytes();

}  // namespace mas::simd
