// Python binding of the bus: thin. Numpy dtypes are built in Python from the offsets exported here; records
// cross as buffers (the same bytes as the C struct). Blocking waits release the GIL, and wake up every
// 100 ms to run Python signal handlers, so Ctrl-C interrupts a wait.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <climits>
#include <cmath>
#include <optional>

#include "ballu/bus/bus.hpp"

namespace py = pybind11;
using namespace ballu::bus;

namespace {

constexpr int64_t kSignalCheckNs = 100'000'000;

const char* error_class(ErrorCode code) {
  switch (code) {
    case ErrorCode::kInvalidArgument: return "InvalidInput";
    case ErrorCode::kSchemaMismatch: return "SchemaMismatch";
    case ErrorCode::kWriterBusy: return "WriterBusy";
    case ErrorCode::kSegmentExists: return "SegmentExists";
    case ErrorCode::kSegmentNotFound: return "SegmentNotFound";
    case ErrorCode::kPermission: return "BusPermissionError";
    case ErrorCode::kCorrupt: return "CorruptSegment";
    case ErrorCode::kRemoved: return "SegmentRemoved";
    case ErrorCode::kSystem: return "BusError";
  }
  return "BusError";
}

// The Python exception classes live in ballu_rt.bus.errors (they derive from ballu_rt.errors.BalluError).
void translate(const Error& e) {
  py::object cls = py::module_::import("ballu_rt.bus.errors").attr(error_class(e.code()));
  py::object exc = cls(e.what());
  exc.attr("channel") = e.channel().empty() ? py::none() : py::object(py::str(e.channel()));
  exc.attr("field") = e.field().empty() ? py::none() : py::object(py::str(e.field()));
  PyErr_SetObject(cls.ptr(), exc.ptr());
}

// A timeout in seconds: any non-negative number, None or inf for ever; NaN and negatives are mistakes.
int64_t deadline_from(std::optional<double> timeout_s) {
  if (!timeout_s) return kForever;
  const double t = *timeout_s;
  if (std::isnan(t) || t < 0) {
    throw Error(ErrorCode::kInvalidArgument, "timeout_s must be a non-negative number of seconds (None or "
                                             "math.inf: wait for ever), got " + std::to_string(t));
  }
  const int64_t now = monotonic_ns();
  if (t >= static_cast<double>(INT64_MAX - now) * 1e-9) return kForever;  // beyond the clock: for ever
  return now + static_cast<int64_t>(t * 1e9);
}

double checked_spin(double spin_s) {
  if (std::isnan(spin_s) || spin_s < 0) {
    throw Error(ErrorCode::kInvalidArgument, "spin_s must be a non-negative number of seconds, got " +
                                                 std::to_string(spin_s));
  }
  return spin_s;
}

// Without the GIL: spins on ready() for up to spin_s (the lowest latency, at the price of a busy core), then
// sleeps in wait(deadline) in slices, checking Python signals between slices.
template <class Ready, class Wait>
bool wait_released(Ready&& ready, Wait&& wait, std::optional<double> timeout_s, double spin_s) {
  const int64_t deadline = deadline_from(timeout_s);
  if (checked_spin(spin_s) > 0) {
    const int64_t now = monotonic_ns();
    const int64_t spin_end = spin_s >= static_cast<double>(INT64_MAX - now) * 1e-9
                                 ? INT64_MAX : now + static_cast<int64_t>(spin_s * 1e9);
    const int64_t spin_until = std::min(deadline == kForever ? INT64_MAX : deadline, spin_end);
    bool got = false;
    {
      py::gil_scoped_release release;
      for (uint32_t i = 0;; ++i) {
        if (ready()) {
          got = true;
          break;
        }
        if (i % 256 == 255 && monotonic_ns() >= spin_until) break;
      }
    }
    if (got) return true;
    if (PyErr_CheckSignals() != 0) throw py::error_already_set();
  }
  for (;;) {
    const int64_t now = monotonic_ns();
    const int64_t slice = deadline == kForever ? now + kSignalCheckNs : std::min(deadline, now + kSignalCheckNs);
    WaitStatus status;
    {
      py::gil_scoped_release release;
      status = wait(slice);
    }
    if (status == WaitStatus::kReady) return true;
    if (PyErr_CheckSignals() != 0) throw py::error_already_set();
    if (deadline != kForever && monotonic_ns() >= deadline) return false;
  }
}

// Records cross as numpy arrays: reading .data()/.nbytes() of a py::array is much cheaper than a buffer request.
const void* record_ptr(const py::array& a, size_t size, const ChannelLayout& ch, bool many) {
  if (!(a.flags() & py::array::c_style)) {
    throw Error(ErrorCode::kInvalidArgument, "channel '" + ch.spec.name + "': the record array is not contiguous",
                ch.spec.name);
  }
  const auto bytes = static_cast<size_t>(a.nbytes());
  if (many ? bytes % size != 0 : bytes != size) {
    throw Error(ErrorCode::kInvalidArgument,
                "channel '" + ch.spec.name + "': " + std::to_string(bytes) + " bytes are not " +
                    (many ? "a whole number of " : "one ") + std::to_string(size) + "-byte record" + (many ? "s" : ""),
                ch.spec.name);
  }
  return a.data();
}

// A new record of `dtype` read by `read`, returned as (numpy.void, seq, t_ns), or None.
template <class Read>
py::object new_sample(const py::dtype& dtype, Read&& read) {
  py::array arr(dtype, std::vector<py::ssize_t>{});
  const ReadResult r = read(arr.mutable_data());
  if (r.seq == 0) return py::none();
  return py::make_tuple(arr[py::tuple()], r.seq, r.t_ns);
}

// A writer as Python holds it: an array of exactly the channel's dtype object is written straight from its
// bytes (one C++ call, no Python frame); anything else goes through `convert` (Python: validates and builds
// the array, or raises InvalidInput naming the field).
struct PyWriter {
  Writer writer;
  py::object dtype;
  py::object convert_one;
  py::object convert_many;

  const void* fast(py::handle obj, bool many) const {
    if (!py::isinstance<py::array>(obj)) return nullptr;
    const auto a = py::reinterpret_borrow<py::array>(obj);
    const auto bytes = static_cast<size_t>(a.nbytes());
    const size_t size = writer.record_size();
    if (a.dtype().ptr() != dtype.ptr() || !(a.flags() & py::array::c_style)) return nullptr;
    if (many ? bytes % size != 0 : bytes != size) return nullptr;
    return a.data();
  }
  uint64_t write(py::handle obj) {
    if (const void* p = fast(obj, false)) return writer.write(p, writer.record_size());
    const auto a = convert_one(obj).cast<py::array>();
    return writer.write(record_ptr(a, writer.record_size(), writer.channel(), false), writer.record_size());
  }
  uint64_t write_many(py::handle obj) {
    const size_t size = writer.record_size();
    if (const void* p = fast(obj, true)) {
      return writer.write_many(p, static_cast<size_t>(py::reinterpret_borrow<py::array>(obj).nbytes()) / size, size);
    }
    const auto a = convert_many(obj).cast<py::array>();
    const void* p = record_ptr(a, size, writer.channel(), true);
    return writer.write_many(p, static_cast<size_t>(a.nbytes()) / size, size);
  }
  uint64_t write_at(py::handle obj, uint64_t first_seq, const py::array_t<int64_t, py::array::c_style | py::array::forcecast>& t_ns) {
    const size_t size = writer.record_size();
    const void* p = fast(obj, true);
    py::array keep;  // the converted records, when they were not already the channel's dtype
    size_t bytes = 0;
    if (p != nullptr) {
      bytes = static_cast<size_t>(py::reinterpret_borrow<py::array>(obj).nbytes());
    } else {
      keep = convert_many(obj).cast<py::array>();
      p = record_ptr(keep, size, writer.channel(), true);
      bytes = static_cast<size_t>(keep.nbytes());
    }
    const size_t count = bytes / size;
    if (static_cast<size_t>(t_ns.size()) != count) {
      throw py::value_error("write_at: " + std::to_string(count) + " records but " + std::to_string(t_ns.size()) +
                            " publish times");
    }
    return writer.write_at(p, count, size, first_seq, t_ns.data());
  }
};

py::dict channel_dict(const ChannelLayout& ch) {
  py::list fields;
  for (const FieldLayout& f : ch.fields) {
    py::tuple shape(f.spec.shape.size());
    for (size_t i = 0; i < f.spec.shape.size(); ++i) shape[i] = f.spec.shape[i];
    fields.append(py::make_tuple(f.spec.name, std::string(dtype_name(f.spec.dtype)), shape, f.offset, f.size));
  }
  py::dict d;
  d["name"] = ch.spec.name;
  d["kind"] = std::string(kind_name(ch.spec.kind));
  d["capacity"] = ch.spec.capacity;
  d["record_size"] = ch.record_size;
  d["record_align"] = ch.record_align;
  d["slot_size"] = ch.slot_size;
  d["offset"] = ch.offset;
  d["fields"] = fields;
  return d;
}

Table table_from_python(const py::list& channels) {
  std::vector<ChannelSpec> specs;
  for (const py::handle item : channels) {
    const auto t = item.cast<py::tuple>();
    ChannelSpec spec;
    spec.name = t[0].cast<std::string>();
    const auto kind_text = t[1].cast<std::string>();
    const auto kind = kind_from_name(kind_text);
    if (!kind) {
      throw Error(ErrorCode::kInvalidArgument,
                  "channel '" + spec.name + "': kind must be 'latest' or 'stream', got '" + kind_text + "'", spec.name);
    }
    spec.kind = *kind;
    const auto capacity = t[2].cast<int64_t>();
    if (capacity < 0 || capacity > static_cast<int64_t>(kMaxCapacity)) {
      throw Error(ErrorCode::kInvalidArgument,
                  "channel '" + spec.name + "': capacity " + std::to_string(capacity) + " is out of range", spec.name);
    }
    spec.capacity = static_cast<uint32_t>(capacity);
    for (const py::handle f : t[3].cast<py::list>()) {
      const auto ft = f.cast<py::tuple>();
      const auto fname = ft[0].cast<std::string>();
      try {
        spec.fields.push_back(parse_field(fname, ft[1].cast<std::string>()));
      } catch (const Error& e) {
        throw Error(e.code(), "channel '" + spec.name + "': " + e.what(), spec.name, fname);
      }
    }
    specs.push_back(std::move(spec));
  }
  return Table::from_specs(std::move(specs));
}

py::dict info_dict(const ChannelInfo& c) {
  py::dict d;
  d["name"] = c.name;
  d["kind"] = std::string(kind_name(c.kind));
  d["capacity"] = c.capacity;
  d["record_size"] = c.record_size;
  d["seq"] = c.seq;
  d["last_write_ns"] = c.last_write_ns;
  d["writer_pid"] = c.writer_pid;
  d["writer_alive"] = c.writer_alive;
  d["lost_total"] = c.lost_total;
  d["takeovers"] = c.takeovers;
  d["writing"] = c.writing;
  return d;
}

}  // namespace

void bind_bus(py::module_& m) {
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const Error& e) {
      translate(e);
    }
  });

  m.def("monotonic_ns", &monotonic_ns, "CLOCK_MONOTONIC in nanoseconds: the bus's clock");
  m.def("validate_namespace", [](const std::string& ns) { validate_namespace(ns); });
  m.def("validate_identifier", [](const std::string& what, const std::string& name) { validate_identifier(what, name); });
  m.attr("MAX_NAME_LENGTH") = kMaxNameLength;
  m.attr("MAX_NAMESPACE_LENGTH") = kMaxNamespaceLength;
  m.attr("LAYOUT_VERSION") = kLayoutVersion;
  m.attr("DEFAULT_SEGMENT_MODE") = static_cast<int>(kDefaultSegmentMode);

  py::class_<Table>(m, "Table", "A validated, laid-out channel table")
      .def(py::init(&table_from_python), py::arg("channels"),
           "channels: [(name, kind, capacity, [(field, type_text), ...]), ...]")
      .def_static("parse", &Table::parse, py::arg("canonical_text"))
      .def_property_readonly("canonical_text", &Table::canonical_text)
      .def_property_readonly("schema_hash", &Table::schema_hash)
      .def_property_readonly("segment_size", &Table::segment_size)
      .def("channels", [](const Table& t) {
        py::list out;
        for (const auto& ch : t.channels()) out.append(channel_dict(ch));
        return out;
      })
      .def("first_difference", [](const Table& self, const Table& wanted) -> std::optional<std::string> {
        if (auto d = self.first_difference(wanted)) return std::string(d->what());
        return std::nullopt;
      });

  py::class_<PyWriter>(m, "Writer")
      .def("write", &PyWriter::write, py::arg("record"),
           "Publish one record (an array of the channel's dtype, or anything the converter accepts); returns its "
           "sequence number")
      .def("write_at", &PyWriter::write_at, py::arg("records"), py::arg("first_seq"), py::arg("t_ns"),
           "mirror write: records numbered first_seq, first_seq + 1, ... published at t_ns (another bus's "
           "numbers and times); resent numbers are dropped, skipped ones are lost records; returns the head")
      .def("write_many", &PyWriter::write_many, py::arg("records"),
           "Publish records in order (streams: one wake-up); returns the last sequence number")
      .def("close", [](PyWriter& w) { w.writer.close(); })
      .def_property_readonly("is_open", [](const PyWriter& w) { return w.writer.is_open(); })
      .def_property_readonly("previous_pid", [](const PyWriter& w) { return w.writer.previous_pid(); })
      .def_property_readonly("record_size", [](const PyWriter& w) { return w.writer.record_size(); });

  py::class_<LatestReader>(m, "LatestReader")
      .def("read", [](LatestReader& r, const py::dtype& dtype) {
            return new_sample(dtype, [&](void* out) { return r.read(out, r.channel().record_size); });
          }, py::arg("dtype"))
      .def("read_new", [](LatestReader& r, const py::dtype& dtype) -> py::object {
            if (!r.has_new()) return py::none();
            return new_sample(dtype, [&](void* out) { return r.read(out, r.channel().record_size); });
          }, py::arg("dtype"))
      .def("read_into", [](LatestReader& r, py::array& a) {
            const size_t size = r.channel().record_size;
            auto* p = const_cast<void*>(record_ptr(a, size, r.channel(), false));
            if (!a.writeable()) throw Error(ErrorCode::kInvalidArgument, "read_into needs a writeable array");
            return r.read(p, size).seq;
          }, py::arg("out"))
      .def("wait", [](LatestReader& r, std::optional<double> timeout_s, double spin_s) {
            return wait_released([&] { return r.has_new(); }, [&](int64_t deadline) { return r.wait_new(deadline); },
                                 timeout_s, spin_s);
          }, py::arg("timeout_s"), py::arg("spin_s") = 0.0)
      .def("wait_into", [](LatestReader& r, py::array& a, std::optional<double> timeout_s, double spin_s) -> uint64_t {
            const size_t size = r.channel().record_size;
            auto* p = const_cast<void*>(record_ptr(a, size, r.channel(), false));
            if (!r.has_new() && !wait_released([&] { return r.has_new(); },
                                               [&](int64_t deadline) { return r.wait_new(deadline); }, timeout_s,
                                               spin_s)) {
              return 0;
            }
            return r.read(p, size).seq;
          }, py::arg("out"), py::arg("timeout_s"), py::arg("spin_s") = 0.0)
      .def_property_readonly("has_new", &LatestReader::has_new)
      .def_property_readonly("last_seq", &LatestReader::last_seq);

  py::class_<StreamReader>(m, "StreamReader")
      .def("read", [](StreamReader& r, const py::dtype& dtype, size_t max_records) -> py::tuple {
            const auto n = static_cast<size_t>(std::min<uint64_t>({r.available(), max_records,
                                                                   r.channel().spec.capacity}));
            py::array records(dtype, std::vector<py::ssize_t>{static_cast<py::ssize_t>(n)});
            py::array_t<uint64_t> seqs(static_cast<py::ssize_t>(n));
            py::array_t<int64_t> t_ns(static_cast<py::ssize_t>(n));
            uint64_t lost = 0;
            const size_t k = r.read(records.mutable_data(), seqs.mutable_data(), t_ns.mutable_data(), n, &lost);
            if (k == n) return py::make_tuple(records, seqs, t_ns, lost);
            // Lapped while reading: fewer records than were available.
            const py::slice head(0, static_cast<py::ssize_t>(k), 1);
            return py::make_tuple(py::object(records)[head], py::object(seqs)[head], py::object(t_ns)[head], lost);
          }, py::arg("dtype"), py::arg("max_records"))
      .def("wait", [](StreamReader& r, std::optional<double> timeout_s, double spin_s) {
            return wait_released([&] { return r.available() > 0; }, [&](int64_t deadline) { return r.wait(deadline); },
                                 timeout_s, spin_s);
          }, py::arg("timeout_s"), py::arg("spin_s") = 0.0)
      .def_property_readonly("available", &StreamReader::available)
      .def_property_readonly("lost", &StreamReader::lost)
      .def_property_readonly("next_seq", &StreamReader::next_seq);

  py::class_<Bus>(m, "Bus")
      .def_static("create", &Bus::create, py::arg("ns"), py::arg("table"), py::arg("replace_stale") = false,
                  py::arg("mode") = kDefaultSegmentMode)
      .def_static("attach", [](const std::string& ns, const Table* expected) { return Bus::attach(ns, expected); },
                  py::arg("ns"), py::arg("table") = nullptr)
      .def_static("remove", &Bus::remove, py::arg("ns"))
      .def_static("path", &Segment::path, py::arg("ns"))
      .def_static("probe", [](const std::string& ns) {
            const SegmentProbe p = Segment::probe(ns);
            py::dict d;
            d["exists"] = p.exists;
            d["complete"] = p.complete;
            d["creator_pid"] = p.creator_pid;
            d["creator_alive"] = p.creator_alive;
            d["size"] = p.size;
            d["owner_uid"] = p.owner_uid;
            d["mode"] = p.mode;
            d["attached"] = p.attached;
            d["attached_pid"] = p.attached_pid;
            d["removed"] = p.removed;
            d["stale"] = p.stale();
            return d;
          }, py::arg("ns"))
      .def_property_readonly("table", &Bus::table, py::return_value_policy::copy)
      .def("header", [](const Bus& b) {
            const Segment::HeaderCopy h = b.segment()->header_copy();
            const Attachments attached = b.segment()->live_attachments();
            py::dict d;
            d["namespace"] = b.segment()->ns();
            d["path"] = Segment::path(b.segment()->ns());
            d["layout_version"] = h.layout_version;
            d["schema_hash"] = h.schema_hash;
            d["size"] = h.total_size;
            d["channel_count"] = h.channel_count;
            d["creator_pid"] = h.creator_pid;
            d["creator_alive"] = process_alive(h.creator_pid, h.creator_start_ticks);
            d["created_realtime_ns"] = h.created_realtime_ns;
            d["created_monotonic_ns"] = h.created_monotonic_ns;
            d["removed"] = h.removed;
            d["attached"] = attached.live;
            return d;
          })
      .def_property_readonly("removed", [](const Bus& b) { return b.segment()->removed(); })
      .def("remove_self", [](const Bus& b) { return b.segment()->remove_self(); })
      .def("info", [](const Bus& b) {
            py::list out;
            for (const ChannelInfo& c : b.info()) out.append(info_dict(c));
            return out;
          })
      .def("writer", [](const Bus& b, const std::string& channel, py::object dtype, py::object convert_one,
                        py::object convert_many) {
            return PyWriter{b.writer(channel), std::move(dtype), std::move(convert_one), std::move(convert_many)};
          }, py::arg("channel"), py::arg("dtype"), py::arg("convert_one"), py::arg("convert_many"))
      .def("latest_reader", [](const Bus& b, const std::string& channel, bool oldest) {
            return b.latest_reader(channel, oldest ? Start::kOldest : Start::kNow);
          }, py::arg("channel"), py::arg("oldest") = false)
      .def("stream_reader", [](const Bus& b, const std::string& channel, bool oldest) {
            return b.stream_reader(channel, oldest ? Start::kOldest : Start::kNow);
          }, py::arg("channel"), py::arg("oldest") = false);
}
