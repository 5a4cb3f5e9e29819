#pragma once
// The machine's memory, for refusing before allocating what cannot fit: a block larger than
// memory may well not fail when allocated (the kernel overcommits, and an arena's large blocks
// are mapped, not touched) but gets the process killed when written, so it must be refused by
// name first.

#include <cstddef>
#include <cstdint>

namespace mas::simd {

// Bytes of physical memory (sysconf), or 0 where the system does not say.
uint64_t physical_memory_bytes();

// `bytes` of anonymous memory from the kernel, page-aligned and zero: its pages cost nothing
// until first written (a replay ring of 10^6 transitions that a run fills a third of), and a
// page only read stays the shared zero page. Throws std::bad_alloc where the kernel refuses.
void* map_zeroed(std::size_t bytes);
// Returns what map_zeroed(bytes) gave.
void unmap(void* p, std::size_t bytes);

}  // namespace mas::simd
