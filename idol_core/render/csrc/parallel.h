// Minimal fork-safe parallel loop: the caller works too, helpers are plain std::threads
// spawned per call, items are taken dynamically. If the OS is slow to schedule a helper
// (oversubscribed cores), the caller simply does more of the items.
#pragma once
#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

namespace idol {

template <typename Fn>
void parallel_for(int n, int nthreads, Fn&& fn) {  // fn(item) for item in [0, n)
  nthreads = std::max(1, std::min(nthreads, n));
  std::atomic<int> next(0);
  auto work = [&] {
    for (int i; (i = next.fetch_add(1, std::memory_order_relaxed)) < n;) fn(i);
  };
  std::vector<std::thread> helpers;
  for (int t = 1; t < nthreads; ++t) helpers.emplace_back(work);
  work();
  for (auto& th : helpers) th.join();
}

}  // namespace idol
