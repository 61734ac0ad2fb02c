#pragma once
// Durable storage of one scene in its directory of the data directory:
//
//   scene.meta                 scene id, voxel size, truncation (written once, atomically)
//   log-<N>.wal                append-only log segments of the sequenced ingest messages
//   snapshot-<N>.snap          every TSDF block, as of the start of segment N (or later)
//
// Files are sequences of framed records: u32 magic "SCRC", u32 payload bytes, u32 CRC-32 of the
// payload (zlib's), payload. A log record holds one TsdfBlocks (the batch bytes as received),
// BlockRemoval or EndOfScene message with its source id and sequence number, a change of the
// scene's state (revision, arrival, voxel size: SceneState; scene.meta holds the first voxel
// size, later ones are state records), or what is known of its capture (CaptureInfo). A
// snapshot holds the state and the capture as of its cut.
//
// Durability: append() writes a record with write(2); sync() makes every appended record
// durable (fdatasync). The scene acknowledges a sequence number only after the sync() that
// covers its record (group commit: one sync covers all records appended before it).
// Snapshots are written to a temporary file, fsynced, renamed and the directory fsynced; then
// the segments and snapshots they replace are deleted. A snapshot is taken while ingest goes
// on, so blocks in it may be newer than its segment; replaying the later segments over it
// (records replace whole blocks) gives exactly the state the log describes.
//
// Recovery reads the newest complete snapshot and replays the segments from its number on. A
// record cut short or failing its CRC ends the log: a torn last record is dropped (the bytes
// are kept beside the segment as <segment>.torn-<offset>), and appends continue in a new
// segment. Older data is never rewritten.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "slamcast/core/block_key.h"
#include "slamcast/core/voxel.h"

namespace slamcast::model_server {

struct SceneMeta {
  std::string scene_id;
  float voxel_size = 0;
  float truncation = 0;
};

// What changes about a scene besides its blocks (ingest.proto, "Revisions" and "Handoff").
struct SceneState {
  uint64_t revision = 0;  // 0: never written
  bool arriving = false;  // a handoff into the scene has not finished
  float voxel_size = 0;
  float truncation = 0;
  bool operator==(const SceneState&) const = default;
};

// What viewers and handoffs need of the capture that made the model: the device's name and the
// capture camera's last CameraUpdate (the slamcast.v1 message, serialized; empty: none known).
struct CaptureInfo {
  std::string device_name;
  std::string camera;
  bool operator==(const CaptureInfo&) const = default;
};

struct LogRecord {
  enum class Type : uint8_t { kBlocks = 1, kRemoval = 2, kEnd = 3, kState = 4, kCapture = 5 };
  Type type = Type::kBlocks;
  std::string source_id;        // empty for kState and kCapture
  uint64_t sequence = 0;        // 0 for kState and kCapture
  std::vector<uint8_t> batch;   // kBlocks: a TSDF block batch (libs/codec)
  std::vector<BlockKey> keys;   // kRemoval
  SceneState state;             // kState
  CaptureInfo capture;          // kCapture
};

// Last applied sequence number per source id.
using SourceSequences = std::map<std::string, uint64_t>;

// What recovery hands to the scene, in order: the snapshot's blocks, then the log's records.
struct RecoveryVisitor {
  // The snapshot's source table (called once, also when there is no snapshot: empty).
  std::function<void(const SourceSequences& sources)> snapshot_sources;
  // The snapshot's state (snapshots written before states were stored have none) and capture
  // (none in snapshots written before captures were stored).
  std::function<void(const SceneState& state)> snapshot_state;
  std::function<void(const CaptureInfo& capture)> snapshot_capture;
  std::function<void(std::vector<BlockKey>& keys, std::vector<TsdfBlock>& blocks)> snapshot_blocks;
  std::function<void(LogRecord& record)> record;
};

struct RecoveryReport {
  SourceSequences snapshot_sources;  // as of the snapshot (records then advance them)
  uint64_t snapshot_segment = 0;     // 0 = no snapshot
  size_t snapshot_blocks = 0;
  size_t records = 0;
  size_t dropped_bytes = 0;          // torn or corrupt tail, kept beside the segment
  bool state_found = false;          // the snapshot or a log record held a SceneState
};

class SceneStorage {
 public:
  // Creates the directory and scene.meta; Error(kAlreadyExists) when scene.meta exists.
  static std::unique_ptr<SceneStorage> create(const std::filesystem::path& dir, const SceneMeta& meta);
  // Reads scene.meta only (Error(kDataLoss) when it is missing or corrupt).
  static SceneMeta read_meta(const std::filesystem::path& dir);
  // Recovers a directory made by create(): snapshot, then log (see the top of this file).
  // Error(kDataLoss) for an unreadable snapshot or meta file.
  static std::unique_ptr<SceneStorage> open(const std::filesystem::path& dir, const RecoveryVisitor& visitor,
                                            RecoveryReport* report = nullptr);

  ~SceneStorage();
  SceneStorage(const SceneStorage&) = delete;
  SceneStorage& operator=(const SceneStorage&) = delete;

  const SceneMeta& meta() const { return meta_; }
  const std::filesystem::path& dir() const { return dir_; }

  // Writes one record to the current segment (not yet durable). On an I/O error the segment is
  // cut back to its size before the call and Error(kUnavailable) is thrown.
  void append(const LogRecord& record);
  // Makes every appended record durable; Error(kUnavailable) on failure.
  void sync();
  // Bytes appended since the last sync().
  uint64_t unsynced_bytes() const { return unsynced_; }

  // Snapshots. start_snapshot() (between appends) closes the current segment (synced) and
  // opens the next one, whose number names the snapshot. write_snapshot() then writes the
  // blocks next_blocks() yields (it fills the vectors, false when done) with the source table
  // as of the cut, and deletes what the snapshot replaces. It may run on another thread while
  // appends continue; one snapshot at a time.
  struct SnapshotCut {
    uint64_t segment = 0;
    SourceSequences sources;
    SceneState state;
    CaptureInfo capture;
  };
  SnapshotCut start_snapshot(const SourceSequences& sources, const SceneState& state, const CaptureInfo& capture);
  void write_snapshot(const SnapshotCut& cut,
                      const std::function<bool(std::vector<BlockKey>&, std::vector<TsdfBlock>&)>& next_blocks);

  // Bytes of every file of the scene directory.
  uint64_t stored_bytes() const;

  // fsync of a directory (after renames in it); Error(kUnavailable) on failure.
  static void sync_directory(const std::filesystem::path& dir);

 private:
  SceneStorage(std::filesystem::path dir, SceneMeta meta);
  void open_segment(uint64_t number);

  std::filesystem::path dir_;
  SceneMeta meta_;
  int fd_ = -1;
  uint64_t segment_ = 0;
  uint64_t segment_bytes_ = 0;
  uint64_t unsynced_ = 0;
};

}  // namespace slamcast::model_server
