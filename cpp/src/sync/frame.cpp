#include "ballu/sync/frame.hpp"

#include <algorithm>

#include "ballu/bus/error.hpp"

namespace ballu::sync {

FrameStatus FrameReader::push(std::span<const std::byte> data) {
  while (status_ == FrameStatus::kOk && !data.empty()) {
    if (!length_) {
      // Gather the 4 length bytes.
      const size_t take = std::min(kFrameHeaderBytes - partial_.size(), data.size());
      partial_.insert(partial_.end(), data.begin(), data.begin() + static_cast<std::ptrdiff_t>(take));
      data = data.subspan(take);
      if (partial_.size() < kFrameHeaderBytes) break;
      const uint32_t n = static_cast<uint32_t>(partial_[0]) | static_cast<uint32_t>(partial_[1]) << 8 |
                         static_cast<uint32_t>(partial_[2]) << 16 | static_cast<uint32_t>(partial_[3]) << 24;
      if (n > max_frame_) {
        status_ = FrameStatus::kOversized;
        error_ = "oversized frame: " + std::to_string(n) + " bytes, limit " + std::to_string(max_frame_);
        break;
      }
      if (n == 0 && !allow_empty_) {
        status_ = FrameStatus::kEmpty;
        error_ = "empty frame (length 0), which this link does not allow";
        break;
      }
      length_ = n;
      partial_.clear();
      partial_.reserve(n);
    }
    const size_t take = std::min(static_cast<size_t>(*length_) - partial_.size(), data.size());
    partial_.insert(partial_.end(), data.begin(), data.begin() + static_cast<std::ptrdiff_t>(take));
    data = data.subspan(take);
    if (partial_.size() == *length_) {
      ready_.push_back(std::move(partial_));
      partial_ = {};
      length_.reset();
    }
  }
  return status_;
}

std::optional<std::vector<std::byte>> FrameReader::pop() {
  if (ready_.empty()) return std::nullopt;
  std::vector<std::byte> out = std::move(ready_.front());
  ready_.pop_front();
  return out;
}

void append_frame(std::vector<std::byte>& out, std::span<const std::byte> payload) {
  if (payload.size() > kMaxFrame) {
    throw bus::Error(bus::ErrorCode::kInvalidArgument, "frame payload of " + std::to_string(payload.size()) +
                                                           " bytes exceeds the limit of " +
                                                           std::to_string(kMaxFrame));
  }
  const auto n = static_cast<uint32_t>(payload.size());
  for (int shift = 0; shift < 32; shift += 8) out.push_back(static_cast<std::byte>((n >> shift) & 0xff));
  out.insert(out.end(), payload.begin(), payload.end());
}

}  // namespace ballu::sync
