// Framing: every split of a stream gives the same frames; oversized and empty lengths stop the reader with a
// message; a close mid-frame is reported.
#include <algorithm>

#include "check.hpp"
#include "sync/common.hpp"

using namespace sync_test;

namespace {

std::vector<std::vector<std::byte>> sample_payloads() {
  std::vector<std::vector<std::byte>> p{bytes("a"), bytes("hello, balloon"), std::vector<std::byte>(300)};
  for (size_t i = 0; i < p[2].size(); ++i) p[2][i] = static_cast<std::byte>(i * 7);
  p.push_back(bytes("last"));
  return p;
}

std::vector<std::vector<std::byte>> drain(FrameReader& r) {
  std::vector<std::vector<std::byte>> out;
  while (auto f = r.pop()) out.push_back(std::move(*f));
  return out;
}

}  // namespace

TEST(frames_split_at_every_byte_boundary) {
  const auto payloads = sample_payloads();
  std::vector<std::byte> stream;
  for (const auto& p : payloads) append_frame(stream, p);
  CHECK_EQ(stream.size(), size_t{4 * 4 + 1 + 14 + 300 + 4});
  const std::span<const std::byte> all(stream);
  // Two pieces split at every position, and three pieces at every pair of positions (a sample).
  for (size_t cut = 0; cut <= stream.size(); ++cut) {
    FrameReader r;
    CHECK(r.push(all.first(cut)) == FrameStatus::kOk);
    CHECK(r.push(all.subspan(cut)) == FrameStatus::kOk);
    CHECK(drain(r) == payloads);
    CHECK(!r.truncated_at_eof());
  }
  for (size_t a = 0; a <= stream.size(); a += 3) {
    for (size_t b = a; b <= stream.size(); b += 5) {
      FrameReader r;
      r.push(all.first(a));
      r.push(all.subspan(a, b - a));
      r.push(all.subspan(b));
      CHECK(drain(r) == payloads);
    }
  }
  // One byte at a time, popping as they complete.
  std::vector<size_t> boundaries{0};
  for (const auto& p : payloads) boundaries.push_back(boundaries.back() + 4 + p.size());
  FrameReader r;
  std::vector<std::vector<std::byte>> got;
  for (size_t i = 0; i < stream.size(); ++i) {
    CHECK(r.push(all.subspan(i, 1)) == FrameStatus::kOk);
    for (auto& f : drain(r)) got.push_back(std::move(f));
    const bool boundary = std::find(boundaries.begin(), boundaries.end(), i + 1) != boundaries.end();
    CHECK_EQ(r.truncated_at_eof(), !boundary);
  }
  CHECK(got == payloads);
}

TEST(oversized_length_stops_the_reader) {
  std::vector<std::byte> stream;
  append_frame(stream, bytes("ok"));
  const uint32_t huge = 0xffff'ffffu;
  for (int s = 0; s < 32; s += 8) stream.push_back(static_cast<std::byte>((huge >> s) & 0xff));
  FrameReader r;
  CHECK(r.push(stream) == FrameStatus::kOversized);
  CHECK_EQ(r.error(), "oversized frame: 4294967295 bytes, limit " + std::to_string(kMaxFrame));
  CHECK(r.failed());
  CHECK(r.push(bytes("more")) == FrameStatus::kOversized);  // refuses further input
  const auto frames = drain(r);
  CHECK_EQ(frames.size(), size_t{1});  // the frame before the bad length is still delivered

  FrameReader small(16);
  std::vector<std::byte> s2;
  append_frame(s2, std::vector<std::byte>(16));
  CHECK(small.push(s2) == FrameStatus::kOk);
  std::vector<std::byte> s3;
  append_frame(s3, std::vector<std::byte>(17));
  CHECK(small.push(std::span<const std::byte>(s3).first(4)) == FrameStatus::kOversized);  // before any payload
  CHECK_EQ(small.error(), std::string("oversized frame: 17 bytes, limit 16"));
  CHECK_THROWS_CODE(append_frame(s3, std::vector<std::byte>(kMaxFrame + 1)), ballu::bus::ErrorCode::kInvalidArgument);
}

TEST(empty_frames_only_where_allowed) {
  std::vector<std::byte> stream;
  append_frame(stream, {});
  append_frame(stream, bytes("x"));
  FrameReader strict;
  CHECK(strict.push(stream) == FrameStatus::kEmpty);
  CHECK(contains(strict.error(), "empty frame"));
  FrameReader lax(kMaxFrame, true);
  for (const std::byte b : stream) lax.push(std::span<const std::byte>(&b, 1));
  const auto frames = drain(lax);
  CHECK_EQ(frames.size(), size_t{2});
  CHECK(frames[0].empty());
  CHECK(frames[1] == bytes("x"));
}

TEST(truncation_at_eof_is_reported) {
  std::vector<std::byte> stream;
  append_frame(stream, bytes("complete"));
  append_frame(stream, bytes("cut short"));
  const std::span<const std::byte> all(stream);
  for (size_t end = 0; end <= stream.size(); ++end) {
    FrameReader r;
    r.push(all.first(end));
    const bool boundary = end == 0 || end == 12 || end == stream.size();
    CHECK_EQ(r.truncated_at_eof(), !boundary);
  }
}
