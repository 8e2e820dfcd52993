#pragma once
// Exact order statistics of large arrays, the protocol's hot spot (six selections per image).
// A bucket select: one histogram pass over [min, max], then std::nth_element on the few values in
// the bucket holding each wanted rank (recursing when a bucket is crowded). The input is only read
// (no full-size copy), and results are exactly the values of the sorted array. 2.3x faster than
// nth_element on 1.8M unordered per-pixel errors (bench/); on nearly sorted coordinate rasters it
// costs about as much as gathering them would.
#include <cstddef>
#include <cstdint>
#include <vector>

namespace skyreg::eval {

// Values of rank ks[j] (0-based, ascending) among the n values v[i] with mask[i] != 0 (mask may be
// null: all). The values must be finite. Returns them in the order of ks; throws when a rank >= count.
// `range`, when given, is {min, max} of the selected values (callers that already made a pass over
// the data pass it to save one); `count`, when nonzero, the number of selected values.
std::vector<double> order_statistics(const double* v, const uint8_t* mask, size_t n, const std::vector<size_t>& ks,
                                     const double* range = nullptr, size_t count = 0);

// Number of i with mask[i] != 0 (or n when mask is null).
size_t count_selected(const uint8_t* mask, size_t n);

}  // namespace skyreg::eval
