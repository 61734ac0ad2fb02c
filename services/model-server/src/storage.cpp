#include "slamcast/model_server/storage.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>

#include <spdlog/spdlog.h>

#include "slamcast/codec/block_batch.h"
#include "slamcast/core/error.h"

namespace slamcast::model_server {
namespace fs = std::filesystem;
namespace {

constexpr uint32_t kFrameMagic = 0x43524353;  // "SCRC"
constexpr size_t kFrameHeaderBytes = 12;
constexpr uint32_t kMaxFrameBytes = 1u << 30;
constexpr uint32_t kFormatVersion = 1;
constexpr uint32_t kSnapshotChunkBlocks = 1024;

// Payload kinds (first byte of a frame's payload).
constexpr uint8_t kMetaFrame = 'M';
constexpr uint8_t kSegmentFrame = 'G';
constexpr uint8_t kLogFrame = 'L';
constexpr uint8_t kSnapshotHeaderFrame = 'H';
constexpr uint8_t kSnapshotStateFrame = 'S';
constexpr uint8_t kSnapshotCaptureFrame = 'C';
constexpr uint8_t kSnapshotBlocksFrame = 'B';
constexpr uint8_t kSnapshotEndFrame = 'E';

[[noreturn]] void io_error(const std::string& what, const fs::path& path) {
  throw Error(ErrorCode::kUnavailable, what + " " + path.string() + ": " + std::strerror(errno));
}

[[noreturn]] void data_loss(const fs::path& path, const std::string& what) {
  throw Error(ErrorCode::kDataLoss, path.string() + ": " + what);
}

uint32_t crc_of(const uint8_t* data, size_t size) {
  uLong crc = crc32(0L, Z_NULL, 0);
  while (size > 0) {
    const uInt chunk = static_cast<uInt>(std::min<size_t>(size, 1u << 30));
    crc = crc32(crc, data, chunk);
    data += chunk;
    size -= chunk;
  }
  return static_cast<uint32_t>(crc);
}

// ---- Little-endian payload writer and reader ----

class Out {
 public:
  Out() { bytes_.resize(kFrameHeaderBytes); }  // room for the frame header
  void u8(uint8_t v) { bytes_.push_back(v); }
  void u16(uint16_t v) { raw(&v, 2); }
  void u32(uint32_t v) { raw(&v, 4); }
  void u64(uint64_t v) { raw(&v, 8); }
  void f32(float v) { raw(&v, 4); }
  void string(const std::string& s) {
    if (s.size() > 0xFFFF) throw Error(ErrorCode::kInvalidArgument, "string too long to store");
    u16(static_cast<uint16_t>(s.size()));
    raw(s.data(), s.size());
  }
  void raw(const void* data, size_t size) {
    const auto* p = static_cast<const uint8_t*>(data);
    bytes_.insert(bytes_.end(), p, p + size);
  }
  // The framed record: header filled in.
  std::vector<uint8_t>& framed() {
    const size_t payload = bytes_.size() - kFrameHeaderBytes;
    if (payload > kMaxFrameBytes) throw Error(ErrorCode::kInvalidArgument, "record too large to store");
    const uint32_t header[3] = {kFrameMagic, static_cast<uint32_t>(payload),
                                crc_of(bytes_.data() + kFrameHeaderBytes, payload)};
    std::memcpy(bytes_.data(), header, sizeof(header));
    return bytes_;
  }

 private:
  std::vector<uint8_t> bytes_;
};

class In {
 public:
  In(std::span<const uint8_t> bytes, const fs::path& path) : bytes_(bytes), path_(path) {}
  uint8_t u8() { return take<uint8_t>(); }
  uint16_t u16() { return take<uint16_t>(); }
  uint32_t u32() { return take<uint32_t>(); }
  uint64_t u64() { return take<uint64_t>(); }
  float f32() { return take<float>(); }
  std::string string() {
    const uint16_t n = u16();
    need(n);
    std::string s(reinterpret_cast<const char*>(bytes_.data() + at_), n);
    at_ += n;
    return s;
  }
  std::span<const uint8_t> rest() {
    auto r = bytes_.subspan(at_);
    at_ = bytes_.size();
    return r;
  }
  void end() {
    if (at_ != bytes_.size()) data_loss(path_, "record has trailing bytes");
  }

 private:
  void need(size_t n) {
    if (bytes_.size() - at_ < n) data_loss(path_, "record is shorter than its content");
  }
  template <class T>
  T take() {
    need(sizeof(T));
    T v;
    std::memcpy(&v, bytes_.data() + at_, sizeof(T));
    at_ += sizeof(T);
    return v;
  }
  std::span<const uint8_t> bytes_;
  size_t at_ = 0;
  const fs::path& path_;
};

// ---- Files ----

void write_all(int fd, const uint8_t* data, size_t size, const fs::path& path) {
  while (size > 0) {
    const ssize_t n = ::write(fd, data, size);
    if (n < 0) {
      if (errno == EINTR) continue;
      io_error("cannot write", path);
    }
    data += n;
    size -= static_cast<size_t>(n);
  }
}

void sync_fd(int fd, const fs::path& path) {
  if (::fdatasync(fd) != 0) io_error("cannot sync", path);
}

void sync_dir(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) io_error("cannot open directory", dir);
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) io_error("cannot sync directory", dir);
}

// Writes a whole file durably under its final name (temporary file, fsync, rename, dir fsync).
void write_file_atomically(const fs::path& path, const std::vector<uint8_t>& bytes) {
  const fs::path tmp = path.string() + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) io_error("cannot create", tmp);
  try {
    write_all(fd, bytes.data(), bytes.size(), tmp);
    sync_fd(fd, tmp);
  } catch (...) {
    ::close(fd);
    throw;
  }
  ::close(fd);
  if (::rename(tmp.c_str(), path.c_str()) != 0) io_error("cannot rename", tmp);
  sync_dir(path.parent_path());
}

std::string numbered(const char* prefix, uint64_t number, const char* suffix) {
  char name[64];
  std::snprintf(name, sizeof(name), "%s%020llu%s", prefix, static_cast<unsigned long long>(number), suffix);
  return name;
}

// Number of "<prefix><20 digits><suffix>", or 0 when the name is not one.
uint64_t number_of(const std::string& name, const std::string& prefix, const std::string& suffix) {
  if (name.size() != prefix.size() + 20 + suffix.size() || name.rfind(prefix, 0) != 0 ||
      name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0) {
    return 0;
  }
  uint64_t n = 0;
  for (size_t i = prefix.size(); i < prefix.size() + 20; ++i) {
    if (name[i] < '0' || name[i] > '9') return 0;
    n = n * 10 + static_cast<uint64_t>(name[i] - '0');
  }
  return n;
}

// Reads framed records from a file, stopping at the first one that is cut short or corrupt.
class FrameReader {
 public:
  explicit FrameReader(const fs::path& path) : path_(path), in_(path, std::ios::binary) {
    if (!in_) io_error("cannot open", path);
    in_.seekg(0, std::ios::end);
    size_ = static_cast<uint64_t>(in_.tellg());
    in_.seekg(0);
  }
  // The next payload; false at the end or at a bad frame (then bad() tells which).
  bool next(std::vector<uint8_t>& payload) {
    start_ = offset_;
    if (offset_ == size_) return false;
    uint32_t header[3];
    if (size_ - offset_ < kFrameHeaderBytes) return broken("a record header is cut short");
    in_.read(reinterpret_cast<char*>(header), sizeof(header));
    if (header[0] != kFrameMagic) return broken("bad record magic");
    if (header[1] > kMaxFrameBytes || header[1] > size_ - offset_ - kFrameHeaderBytes) {
      return broken("a record is cut short");
    }
    payload.resize(header[1]);
    in_.read(reinterpret_cast<char*>(payload.data()), header[1]);
    if (!in_) return broken("read error");
    if (crc_of(payload.data(), payload.size()) != header[2]) return broken("record CRC mismatch");
    offset_ += kFrameHeaderBytes + header[1];
    return true;
  }
  bool bad() const { return !problem_.empty(); }
  const std::string& problem() const { return problem_; }
  // Offset of the record next() last tried.
  uint64_t record_start() const { return start_; }
  uint64_t size() const { return size_; }

 private:
  bool broken(const char* why) {
    problem_ = why;
    return false;
  }
  fs::path path_;
  std::ifstream in_;
  uint64_t size_ = 0;
  uint64_t offset_ = 0;
  uint64_t start_ = 0;
  std::string problem_;
};

std::vector<uint8_t> meta_record(const SceneMeta& meta) {
  Out out;
  out.u8(kMetaFrame);
  out.u32(kFormatVersion);
  out.string(meta.scene_id);
  out.f32(meta.voxel_size);
  out.f32(meta.truncation);
  return std::move(out.framed());
}

void put_state(Out& out, const SceneState& state) {
  out.u64(state.revision);
  out.u8(state.arriving ? 1 : 0);
  out.f32(state.voxel_size);
  out.f32(state.truncation);
}

SceneState take_state(In& in) {
  SceneState state;
  state.revision = in.u64();
  state.arriving = in.u8() != 0;
  state.voxel_size = in.f32();
  state.truncation = in.f32();
  return state;
}

void put_capture(Out& out, const CaptureInfo& capture) {
  out.string(capture.device_name);
  out.string(capture.camera);
}

CaptureInfo take_capture(In& in) {
  CaptureInfo capture;
  capture.device_name = in.string();
  capture.camera = in.string();
  return capture;
}

// Keeps the bytes from `offset` on beside the file, then cuts the file there.
size_t cut_tail(const fs::path& path, uint64_t offset, uint64_t size) {
  const size_t dropped = static_cast<size_t>(size - offset);
  if (dropped > 0) {
    std::ifstream in(path, std::ios::binary);
    in.seekg(static_cast<std::streamoff>(offset));
    std::vector<char> tail(dropped);
    in.read(tail.data(), static_cast<std::streamsize>(dropped));
    const fs::path kept = path.string() + ".torn-" + std::to_string(offset);
    std::ofstream out(kept, std::ios::binary | std::ios::trunc);
    out.write(tail.data(), static_cast<std::streamsize>(dropped));
    out.close();
    if (!out) io_error("cannot keep the torn tail in", kept);
  }
  if (::truncate(path.c_str(), static_cast<off_t>(offset)) != 0) io_error("cannot truncate", path);
  const int fd = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (fd >= 0) {
    ::fdatasync(fd);
    ::close(fd);
  }
  sync_dir(path.parent_path());
  return dropped;
}

}  // namespace

// ---- SceneStorage --------------------------------------------------------------------------------

SceneStorage::SceneStorage(fs::path dir, SceneMeta meta) : dir_(std::move(dir)), meta_(std::move(meta)) {}

SceneStorage::~SceneStorage() {
  if (fd_ >= 0) {
    ::fdatasync(fd_);
    ::close(fd_);
  }
}

std::unique_ptr<SceneStorage> SceneStorage::create(const fs::path& dir, const SceneMeta& meta) {
  if (fs::exists(dir / "scene.meta")) {
    throw Error(ErrorCode::kAlreadyExists, "scene directory " + dir.string() + " exists");
  }
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw Error(ErrorCode::kUnavailable, "cannot create " + dir.string() + ": " + ec.message());
  sync_dir(dir.parent_path());
  write_file_atomically(dir / "scene.meta", meta_record(meta));
  std::unique_ptr<SceneStorage> storage(new SceneStorage(dir, meta));
  storage->open_segment(1);
  return storage;
}

SceneMeta SceneStorage::read_meta(const fs::path& dir) {
  const fs::path path = dir / "scene.meta";
  if (!fs::exists(path)) data_loss(path, "missing");
  FrameReader reader(path);
  std::vector<uint8_t> payload;
  if (!reader.next(payload)) data_loss(path, reader.bad() ? reader.problem() : "empty");
  In in(payload, path);
  if (in.u8() != kMetaFrame || in.u32() != kFormatVersion) data_loss(path, "not a scene meta file of this version");
  SceneMeta meta;
  meta.scene_id = in.string();
  meta.voxel_size = in.f32();
  meta.truncation = in.f32();
  in.end();
  return meta;
}

std::unique_ptr<SceneStorage> SceneStorage::open(const fs::path& dir, const RecoveryVisitor& visitor,
                                                 RecoveryReport* report_out) {
  RecoveryReport report;
  std::unique_ptr<SceneStorage> storage(new SceneStorage(dir, read_meta(dir)));

  std::vector<uint64_t> segments, snapshots;
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    if (name.size() > 4 && name.compare(name.size() - 4, 4, ".tmp") == 0) {
      fs::remove(entry.path());  // an unfinished snapshot or meta file
      continue;
    }
    if (const uint64_t n = number_of(name, "log-", ".wal")) segments.push_back(n);
    if (const uint64_t n = number_of(name, "snapshot-", ".snap")) snapshots.push_back(n);
  }
  std::sort(segments.begin(), segments.end());
  std::sort(snapshots.begin(), snapshots.end());

  // The newest snapshot; older ones are left over from an interrupted cleanup.
  SourceSequences sources;
  if (!snapshots.empty()) {
    report.snapshot_segment = snapshots.back();
    const fs::path path = dir / numbered("snapshot-", report.snapshot_segment, ".snap");
    FrameReader reader(path);
    std::vector<uint8_t> payload;
    if (!reader.next(payload)) data_loss(path, "no snapshot header");
    {
      In in(payload, path);
      if (in.u8() != kSnapshotHeaderFrame || in.u32() != kFormatVersion) data_loss(path, "not a snapshot of this version");
      if (in.u64() != report.snapshot_segment) data_loss(path, "snapshot number differs from its name");
      const uint32_t count = in.u32();
      for (uint32_t i = 0; i < count; ++i) {
        std::string id = in.string();
        sources[id] = in.u64();
      }
      in.end();
    }
    report.snapshot_sources = sources;
    if (visitor.snapshot_sources) visitor.snapshot_sources(sources);
    bool ended = false;
    while (reader.next(payload)) {
      In in(payload, path);
      const uint8_t kind = in.u8();
      if (kind == kSnapshotStateFrame) {
        const SceneState state = take_state(in);
        in.end();
        report.state_found = true;
        if (visitor.snapshot_state) visitor.snapshot_state(state);
        continue;
      }
      if (kind == kSnapshotCaptureFrame) {
        const CaptureInfo capture = take_capture(in);
        in.end();
        if (visitor.snapshot_capture) visitor.snapshot_capture(capture);
        continue;
      }
      if (kind == kSnapshotEndFrame) {
        if (in.u64() != report.snapshot_blocks) data_loss(path, "snapshot block count differs");
        in.end();
        ended = true;
        break;
      }
      if (kind != kSnapshotBlocksFrame) data_loss(path, "unknown snapshot record");
      codec::TsdfBatch batch;
      try {
        batch = codec::decode_tsdf_batch(in.rest(), codec::DecodeLimits{kSnapshotChunkBlocks});
      } catch (const Error& e) {
        data_loss(path, std::string("undecodable blocks: ") + e.what());
      }
      report.snapshot_blocks += batch.keys.size();
      if (visitor.snapshot_blocks) visitor.snapshot_blocks(batch.keys, batch.blocks);
    }
    if (!ended) data_loss(path, reader.bad() ? reader.problem() : "snapshot ends early");
  } else if (visitor.snapshot_sources) {
    visitor.snapshot_sources(sources);
  }

  // Then the log from the snapshot's segment on.
  uint64_t last_segment = report.snapshot_segment;
  bool stopped = false;
  for (const uint64_t segment : segments) {
    last_segment = std::max(last_segment, segment);
    const fs::path path = dir / numbered("log-", segment, ".wal");
    if (segment < report.snapshot_segment) {
      fs::remove(path);  // covered by the snapshot; its deletion was interrupted
      continue;
    }
    if (stopped) {
      // After a corrupt record the rest cannot be applied in order: keep it aside.
      spdlog::error("scene {}: segment {} follows a damaged record; kept as {}.damaged, not replayed",
                    storage->meta_.scene_id, path.string(), path.string());
      fs::rename(path, path.string() + ".damaged");
      continue;
    }
    FrameReader reader(path);
    std::vector<uint8_t> payload;
    bool header_seen = false;
    while (reader.next(payload)) {
      In in(payload, path);
      const uint8_t kind = in.u8();
      if (!header_seen) {
        if (kind != kSegmentFrame || in.u32() != kFormatVersion || in.u64() != segment) {
          data_loss(path, "bad segment header");
        }
        in.end();
        header_seen = true;
        continue;
      }
      if (kind != kLogFrame) data_loss(path, "unknown log record");
      LogRecord record;
      const uint8_t type = in.u8();
      if (type < 1 || type > 5) data_loss(path, "unknown log record type");
      record.type = static_cast<LogRecord::Type>(type);
      record.sequence = in.u64();
      record.source_id = in.string();
      if (record.type == LogRecord::Type::kBlocks) {
        const auto rest = in.rest();
        record.batch.assign(rest.begin(), rest.end());
      } else if (record.type == LogRecord::Type::kRemoval) {
        const uint32_t count = in.u32();
        record.keys.reserve(count);
        for (uint32_t i = 0; i < count; ++i) record.keys.emplace_back(in.u64());
        in.end();
      } else if (record.type == LogRecord::Type::kState) {
        record.state = take_state(in);
        in.end();
        report.state_found = true;
      } else if (record.type == LogRecord::Type::kCapture) {
        record.capture = take_capture(in);
        in.end();
      } else {
        in.end();
      }
      ++report.records;
      if (visitor.record) visitor.record(record);
    }
    if (reader.bad()) {
      spdlog::warn("scene {}: {} at offset {} of {}; the log ends there ({} bytes kept beside it)", storage->meta_.scene_id,
                   reader.problem(), reader.record_start(), path.string(), reader.size() - reader.record_start());
      report.dropped_bytes += cut_tail(path, reader.record_start(), reader.size());
      stopped = true;
    }
  }
  storage->open_segment(last_segment + 1);
  if (report_out) *report_out = report;
  return storage;
}

void SceneStorage::open_segment(uint64_t number) {
  const fs::path path = dir_ / numbered("log-", number, ".wal");
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) io_error("cannot create", path);
  Out out;
  out.u8(kSegmentFrame);
  out.u32(kFormatVersion);
  out.u64(number);
  const auto& bytes = out.framed();
  try {
    write_all(fd, bytes.data(), bytes.size(), path);
    sync_fd(fd, path);
    sync_dir(dir_);
  } catch (...) {
    ::close(fd);
    throw;
  }
  if (fd_ >= 0) ::close(fd_);
  fd_ = fd;
  segment_ = number;
  segment_bytes_ = bytes.size();
  unsynced_ = 0;
}

void SceneStorage::append(const LogRecord& record) {
  Out out;
  out.u8(kLogFrame);
  out.u8(static_cast<uint8_t>(record.type));
  out.u64(record.sequence);
  out.string(record.source_id);
  if (record.type == LogRecord::Type::kBlocks) {
    out.raw(record.batch.data(), record.batch.size());
  } else if (record.type == LogRecord::Type::kRemoval) {
    out.u32(static_cast<uint32_t>(record.keys.size()));
    for (BlockKey key : record.keys) out.u64(key.packed());
  } else if (record.type == LogRecord::Type::kState) {
    put_state(out, record.state);
  } else if (record.type == LogRecord::Type::kCapture) {
    put_capture(out, record.capture);
  }
  const auto& bytes = out.framed();
  const fs::path path = dir_ / numbered("log-", segment_, ".wal");
  try {
    write_all(fd_, bytes.data(), bytes.size(), path);
  } catch (...) {
    // Nothing of a failed record may stay in front of the next one.
    if (::ftruncate(fd_, static_cast<off_t>(segment_bytes_)) != 0) {
      spdlog::error("scene {}: cannot cut {} back after a failed write", meta_.scene_id, path.string());
    }
    throw;
  }
  segment_bytes_ += bytes.size();
  unsynced_ += bytes.size();
}

void SceneStorage::sync() {
  if (unsynced_ == 0) return;
  sync_fd(fd_, dir_ / numbered("log-", segment_, ".wal"));
  unsynced_ = 0;
}

SceneStorage::SnapshotCut SceneStorage::start_snapshot(const SourceSequences& sources, const SceneState& state,
                                                       const CaptureInfo& capture) {
  sync();
  open_segment(segment_ + 1);
  return SnapshotCut{segment_, sources, state, capture};
}

void SceneStorage::write_snapshot(const SnapshotCut& cut,
                                  const std::function<bool(std::vector<BlockKey>&, std::vector<TsdfBlock>&)>& next_blocks) {
  const fs::path path = dir_ / numbered("snapshot-", cut.segment, ".snap");
  const fs::path tmp = path.string() + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) io_error("cannot create", tmp);
  try {
    Out header;
    header.u8(kSnapshotHeaderFrame);
    header.u32(kFormatVersion);
    header.u64(cut.segment);
    header.u32(static_cast<uint32_t>(cut.sources.size()));
    for (const auto& [id, sequence] : cut.sources) {
      header.string(id);
      header.u64(sequence);
    }
    const auto& header_bytes = header.framed();
    write_all(fd, header_bytes.data(), header_bytes.size(), tmp);
    Out state;
    state.u8(kSnapshotStateFrame);
    put_state(state, cut.state);
    const auto& state_bytes = state.framed();
    write_all(fd, state_bytes.data(), state_bytes.size(), tmp);
    Out capture;
    capture.u8(kSnapshotCaptureFrame);
    put_capture(capture, cut.capture);
    const auto& capture_bytes = capture.framed();
    write_all(fd, capture_bytes.data(), capture_bytes.size(), tmp);
    uint64_t total = 0;
    std::vector<BlockKey> keys;
    std::vector<TsdfBlock> blocks;
    while (true) {
      keys.clear();
      blocks.clear();
      if (!next_blocks(keys, blocks)) break;
      if (keys.empty()) continue;
      for (size_t begin = 0; begin < keys.size(); begin += kSnapshotChunkBlocks) {
        const size_t n = std::min<size_t>(kSnapshotChunkBlocks, keys.size() - begin);
        const auto batch = codec::encode_tsdf_batch(codec::CodecId::kTsdfShuffleZstd,
                                                    std::span<const BlockKey>(keys).subspan(begin, n),
                                                    std::span<const TsdfBlock>(blocks).subspan(begin, n));
        Out chunk;
        chunk.u8(kSnapshotBlocksFrame);
        chunk.raw(batch.data(), batch.size());
        const auto& bytes = chunk.framed();
        write_all(fd, bytes.data(), bytes.size(), tmp);
        total += n;
      }
    }
    Out end;
    end.u8(kSnapshotEndFrame);
    end.u64(total);
    const auto& end_bytes = end.framed();
    write_all(fd, end_bytes.data(), end_bytes.size(), tmp);
    if (::fsync(fd) != 0) io_error("cannot sync", tmp);
  } catch (...) {
    ::close(fd);
    fs::remove(tmp);
    throw;
  }
  ::close(fd);
  if (::rename(tmp.c_str(), path.c_str()) != 0) io_error("cannot rename", tmp);
  sync_dir(dir_);
  // What the snapshot replaces.
  for (const auto& entry : fs::directory_iterator(dir_)) {
    const std::string name = entry.path().filename().string();
    const uint64_t segment = number_of(name, "log-", ".wal");
    const uint64_t snapshot = number_of(name, "snapshot-", ".snap");
    if ((segment != 0 && segment < cut.segment) || (snapshot != 0 && snapshot < cut.segment)) {
      std::error_code ec;
      fs::remove(entry.path(), ec);
    }
  }
}

void SceneStorage::sync_directory(const fs::path& dir) { sync_dir(dir); }

uint64_t SceneStorage::stored_bytes() const {
  uint64_t bytes = 0;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(dir_, ec)) {
    if (entry.is_regular_file(ec)) bytes += entry.file_size(ec);
  }
  return bytes;
}

}  // namespace slamcast::model_server
