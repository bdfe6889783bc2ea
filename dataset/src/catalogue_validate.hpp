// Structural check of a catalogue against dataset/schema/catalogue.json (the machine-readable
// form of dataset/SCHEMA.md, shared with python/mdreg/catalogue.py): every attribute, group and
// dataset the schema names, with its type, rank and shape, and every link and dataset storage of
// the file, before any data is read or allocated.
#pragma once
#include <hdf5.h>

#include <cstddef>
#include <functional>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "mdreg/metadata.hpp"

namespace mdreg {

// The schema table compiled into the library.
const Json& CatalogueSchemaTable();

// The names of a group's links, in one pass over the group (H5Literate; a name by index walks
// the group's links each time, which made 3000 scenes quadratic). Throws mdreg::Error on failure.
std::vector<std::string> LinkNames(hid_t group);

// -- schema version 3: an index file and part files (SCHEMA.md "Edits in O(edit)") -------------
inline constexpr int kPartsVersion = 3;

// Where a version-3 catalogue's parts are: <index dir>/<catalogue_id>.parts, named from the
// catalogue's own id (its root attribute catalogue_id), not from the index's file name, so that
// the index may be renamed or copied within its directory (SCHEMA.md "Parts"). `index` is the
// index file with links resolved; the id is set from the index's validated root attribute.
inline constexpr std::size_t kMaxCatalogueIdChars = 64;
struct PartsLayout {
  std::string base;  // the index's directory, e.g. /data
  std::string id;    // the catalogue_id, e.g. 3f2a...
  std::string dir;   // e.g. /data/3f2a....parts
  std::string DirName() const { return PartsDirName(id); }
  std::string PathOf(const std::string& part) const { return dir + "/" + part; }
  static std::string PartsDirName(const std::string& id) { return id + ".parts"; }
  void SetId(const std::string& catalogue_id) {
    id = catalogue_id;
    dir = base + "/" + DirName();
  }
};
PartsLayout LayoutFor(const std::string& index);
// A catalogue_id that can name a parts directory: 1..kMaxCatalogueIdChars lowercase hex digits.
bool IsPartsId(const std::string& id);
// The lock writers of the catalogue `id` in `dir` take besides the index's own: edits of two
// copies of one index (which name the same parts) take turns. `.<id>.parts.lock` in dir.
std::string PartsLockPath(const std::string& dir, const std::string& id);

// Part file names: <stem>.<generation>.h5, stem a plain name (a scene name, or "frames"),
// generation 1.. without leading zeros. False (and nothing set) for any other name.
bool ParsePartName(const std::string& file, std::string* stem, long long* generation);
std::string PartName(const std::string& stem, long long generation);

// An external link's value, read without following it; false when `name` (below loc) is not one.
struct ExternalLinkValue {
  std::string file, object;
};
bool ReadExternalLink(hid_t loc, const std::string& name, ExternalLinkValue* out);

// The part a version-3 index's link /scenes/<name> (frames: /frames/<name>) names, checked against
// the naming rule before anything is opened through it: `<catalogue_id>.parts/<name>.<generation>.h5`
// and object `/` (frames: `<catalogue_id>.parts/frames.<generation>.h5`, object `/<name>`). Returns the
// part's file name. Throws "<path>: <object>: ...; expected ..." otherwise.
std::string CheckIndexLink(const std::string& path, const PartsLayout& layout, bool frames, const std::string& name,
                           const ExternalLinkValue& link);
// The part exists in the layout's directory as a regular file (not a link): throws naming it.
void CheckPartFile(const std::string& path, const std::string& object, const PartsLayout& layout,
                   const std::string& part);
// HDF5 resolves external links through HDF5_EXT_PREFIX before anything else: set, a planted file
// could be read, so version-3 catalogues are refused while it is set.
void RefuseExtPrefix(const std::string& path);

// A version-3 scene part (its root group is the scene; SCHEMA.md). Its A and B may be external
// links `frames.<generation>.h5` : `/<key>` to a frames part of the layout (a pair sample's rgb and
// xyz: `/<key>/rgb`, `/<key>/xyz`), each checked and its part and key handed to check_frames_part
// (which validates that frame, e.g. once per reader) before the link is followed.
void ValidateScenePart(
    hid_t file, const std::string& path, const PartsLayout& layout,
    const std::function<void(const std::string& frames_part, const std::string& key)>& check_frames_part);
// A version-3 frames part: every child of its root a frame group (hard links only); with `key`,
// only that frame (a frames part of an import holds thousands; a scene needs two).
void ValidateFramesPart(hid_t file, const std::string& path, const std::string& key = "");

// A version-3 index's links as the check read them: scene (frames) name -> the part file it names,
// checked against the naming rule (CheckIndexLink), not yet against the directory (CheckPartFile).
// And the names of its /summaries children (each checked as a summary dataset).
struct IndexLinks {
  std::map<std::string, std::string> scenes, frames;
  std::set<std::string> summaries;
};
// Throws mdreg::Error "<path>: <object>: <problem>; expected <form>" at the first violation: also
// any link other than a hard link, virtual or external storage, a filter not in the table, chunks
// below its minimum size and strings over its limits. Turns HDF5's plugin loading off first.
// A version-3 file is checked as an index (its links against the naming rule of `layout`, which
// must then be given and gets the index's validated catalogue_id; its parts are checked when they
// are first read). `links`, when given, gets a version-3 index's links as read (each once).
void ValidateCatalogue(hid_t file, const std::string& path, PartsLayout* layout = nullptr, IndexLinks* links = nullptr);
// The catalogue_id of `file` if it is a valid version-3 index (checked as ValidateCatalogue
// does, its links against its own id's parts directory beside `index`); false for a valid file
// of an earlier version, which is not read further. Throws as ValidateCatalogue on a bad file.
bool ValidIndexId(hid_t file, const std::string& path, const std::string& index, std::string* id);
// Whether `file` says it is an mdreg catalogue of `id`: its root attribute `schema` is the
// catalogue's and its `catalogue_id` is `id` (both strings within the string limit). False when it
// says otherwise (no such attributes, other values or types). Throws naming the attribute when
// they cannot be read or checked.
bool ClaimsCatalogueId(hid_t file, const std::string& path, const std::string& id);

// Turns HDF5's dynamic loading of filter plugins off in this process (H5PLset_loading_state(0)):
// called before any catalogue is opened, so that no file can make HDF5 run a library's code.
void DisableHdf5Plugins();

}  // namespace mdreg
