// Filling and reading a channel's record from C++ by field name, with the types checked once, when the C++
// side opens the channel: channels.yaml stays the one definition of every record (no C struct repeats it).
//
//   const auto t = bus::field(writer.channel(), "t_ns", bus::DType::kInt64, 1);      // throws if it differs
//   const auto a = bus::field(writer.channel(), "accel_m_per_s2", bus::DType::kFloat32, 3);
//   std::vector<std::byte> rec(writer.record_size());
//   bus::put(rec.data(), t, &now_ns);  bus::put(rec.data(), a, accel);  writer.write(rec.data(), rec.size());
//
// `field` throws Error(kInvalidArgument) naming the channel, the field, the type the C++ code needs and the one
// the channel has, so a launch file that remaps a role onto an incompatible channel fails at start-up with
// that sentence, never with garbage in a record. `put`/`get` are memcpy at the checked offset (records are
// C-laid-out, layout.hpp): no alignment assumptions, no allocation.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <optional>
#include <string>
#include <string_view>

#include "ballu/bus/error.hpp"
#include "ballu/bus/layout.hpp"

namespace ballu::bus {

struct FieldRef {
  uint32_t offset = 0;
  uint32_t count = 0;  // elements
  DType dtype = DType::kUInt8;
};

inline std::optional<FieldRef> find_field(const ChannelLayout& ch, std::string_view name) noexcept {
  for (const FieldLayout& f : ch.fields) {
    if (f.spec.name == name) return FieldRef{f.offset, static_cast<uint32_t>(f.spec.count()), f.spec.dtype};
  }
  return std::nullopt;
}

inline FieldRef field(const ChannelLayout& ch, std::string_view name, DType dtype, uint32_t count) {
  const std::string want = std::string(dtype_name(dtype)) + (count == 1 ? "" : "[" + std::to_string(count) + "]");
  const auto f = find_field(ch, name);
  if (!f) {
    throw Error(ErrorCode::kInvalidArgument, "channel '" + ch.spec.name + "' has no field '" + std::string(name) +
                                                 "' (" + want + "), which this driver writes or reads");
  }
  if (f->dtype != dtype || f->count != count) {
    std::string have;
    for (const FieldLayout& fl : ch.fields) {
      if (fl.spec.name == name) have = fl.spec.type_text();
    }
    throw Error(ErrorCode::kInvalidArgument, "channel '" + ch.spec.name + "' field '" + std::string(name) +
                                                 "' is " + have + "; this driver needs " + want);
  }
  return *f;
}

template <class T>
inline void put(std::byte* record, const FieldRef& f, const T* values) noexcept {
  std::memcpy(record + f.offset, values, sizeof(T) * f.count);
}
template <class T>
inline void put_one(std::byte* record, const FieldRef& f, T value) noexcept {
  std::memcpy(record + f.offset, &value, sizeof(T));
}
template <class T>
inline void get(const std::byte* record, const FieldRef& f, T* out) noexcept {
  std::memcpy(out, record + f.offset, sizeof(T) * f.count);
}
template <class T>
inline T get_one(const std::byte* record, const FieldRef& f) noexcept {
  T v{};
  std::memcpy(&v, record + f.offset, sizeof(T));
  return v;
}

}  // namespace ballu::bus
