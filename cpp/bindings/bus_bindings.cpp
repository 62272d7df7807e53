// Python binding of the bus: thin. Numpy dtypes are built in Python from the offsets exported here; records
// cross as buffers (the same bytes as the C struct). Blocking waits release the GIL, and wake up every
// 100 ms to run Python signal handlers, so Ctrl-C interrupts a wait.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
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

int64_t deadline_from(std::optional<double> timeout_s) {
  if (!timeout_s) return kForever;
  const double t = std::max(0.0, *timeout_s);
  return monotonic_ns() + static_cast<int64_t>(t * 1e9);
}

// Runs wait(deadline) without the GIL, in slices, checking Python signals between slices.
template <class Wait>
bool wait_released(Wait&& wait, std::optional<double> timeout_s) {
  const int64_t deadline = deadline_from(timeout_s);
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

py::buffer_info writable(const py::buffer& b, size_t size, const ChannelLayout& ch) {
  py::buffer_info info = b.request(true);
  const auto bytes = static_cast<size_t>(info.size * info.itemsize);
  if (bytes != size) {
    throw Error(ErrorCode::kInvalidArgument,
                "channel '" + ch.spec.name + "': a buffer of " + std::to_string(bytes) + " bytes, but its record has " +
                    std::to_string(size) + " bytes",
                ch.spec.name);
  }
  return info;
}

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

  py::class_<Writer>(m, "Writer")
      .def("write", [](Writer& w, const py::buffer& b) {
            const py::buffer_info info = writable(b, w.record_size(), w.channel());
            return w.write(info.ptr, w.record_size());
          })
      .def("write_many", [](Writer& w, const py::buffer& b) {
            py::buffer_info info = b.request();
            const auto bytes = static_cast<size_t>(info.size * info.itemsize);
            if (bytes % w.record_size() != 0) {
              throw Error(ErrorCode::kInvalidArgument, "channel '" + w.channel().spec.name + "': " +
                          std::to_string(bytes) + " bytes are not a whole number of " +
                          std::to_string(w.record_size()) + "-byte records", w.channel().spec.name);
            }
            return w.write_many(info.ptr, bytes / w.record_size(), w.record_size());
          })
      .def("close", &Writer::close)
      .def_property_readonly("is_open", &Writer::is_open)
      .def_property_readonly("previous_pid", &Writer::previous_pid)
      .def_property_readonly("record_size", &Writer::record_size);

  py::class_<LatestReader>(m, "LatestReader")
      .def("read_into", [](LatestReader& r, const py::buffer& b) -> std::optional<std::pair<uint64_t, int64_t>> {
            const py::buffer_info info = writable(b, r.channel().record_size, r.channel());
            const ReadResult res = r.read(info.ptr, r.channel().record_size);
            if (res.seq == 0) return std::nullopt;
            return std::make_pair(res.seq, res.t_ns);
          })
      .def("wait", [](LatestReader& r, std::optional<double> timeout_s) {
            return wait_released([&](int64_t deadline) { return r.wait_new(deadline); }, timeout_s);
          }, py::arg("timeout_s"))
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
      .def("wait", [](StreamReader& r, std::optional<double> timeout_s) {
            return wait_released([&](int64_t deadline) { return r.wait(deadline); }, timeout_s);
          }, py::arg("timeout_s"))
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
            return d;
          }, py::arg("ns"))
      .def_property_readonly("table", &Bus::table, py::return_value_policy::copy)
      .def("header", [](const Bus& b) {
            const SegmentHeader& h = b.segment()->header();
            py::dict d;
            d["namespace"] = b.segment()->ns();
            d["path"] = Segment::path(b.segment()->ns());
            d["layout_version"] = h.layout_version;
            d["schema_hash"] = h.schema_hash;
            d["size"] = h.total_size;
            d["channel_count"] = h.channel_count;
            d["creator_pid"] = h.creator_pid;
            d["creator_alive"] = b.segment()->creator_alive();
            d["created_realtime_ns"] = h.created_realtime_ns;
            d["created_monotonic_ns"] = h.created_monotonic_ns;
            d["removed"] = b.segment()->removed();
            return d;
          })
      .def_property_readonly("removed", [](const Bus& b) { return b.segment()->removed(); })
      .def("info", [](const Bus& b) {
            py::list out;
            for (const ChannelInfo& c : b.info()) out.append(info_dict(c));
            return out;
          })
      .def("writer", &Bus::writer, py::arg("channel"))
      .def("latest_reader", &Bus::latest_reader, py::arg("channel"))
      .def("stream_reader", [](const Bus& b, const std::string& channel, bool oldest) {
            return b.stream_reader(channel, oldest ? StreamReader::Start::kOldest : StreamReader::Start::kNow);
          }, py::arg("channel"), py::arg("oldest") = false);
}
