/* A session folder as a bundle zip, packed in the browser (no outside library).
 *
 * POST /bundles takes a zip (one top-level folder holding session.json is fine, the server
 * finds it); a folder chosen with <input webkitdirectory> or dropped on the page is packed
 * here as a STORE-only zip (no compression: PNG and float32 clouds barely shrink), so the
 * server keeps its one upload path, its limits and its worker parsing.
 */
const BundleZip = (() => {
  const CRC_TABLE = (() => {
    const t = new Uint32Array(256);
    for (let n = 0; n < 256; n++) {
      let c = n;
      for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
      t[n] = c >>> 0;
    }
    return t;
  })();

  function crc32(bytes) {
    let c = 0xffffffff;
    for (let i = 0; i < bytes.length; i++) c = CRC_TABLE[(c ^ bytes[i]) & 0xff] ^ (c >>> 8);
    return (c ^ 0xffffffff) >>> 0;
  }

  /** Skipped when packing: hidden files and folders (.DS_Store, .git, __MACOSX). */
  function skipped(path) {
    return path.split("/").some((part) => part.startsWith(".") || part === "__MACOSX");
  }

  /** ``[{path, file}]`` (paths relative, "/"-separated) → a Blob holding a STORE-only zip. */
  async function pack(entries) {
    const enc = new TextEncoder();
    const parts = [];
    const central = [];
    let offset = 0;
    for (const { path, file } of entries) {
      const name = enc.encode(path);
      const data = new Uint8Array(await file.arrayBuffer());
      const crc = crc32(data);
      // local file header: version 2.0, flag bit 11 (UTF-8 names), method 0 (store), no date
      const head = new DataView(new ArrayBuffer(30));
      head.setUint32(0, 0x04034b50, true);
      head.setUint16(4, 20, true);
      head.setUint16(6, 0x0800, true);
      head.setUint16(8, 0, true);
      head.setUint16(10, 0, true);
      head.setUint16(12, 0x21, true);  // 1980-01-01
      head.setUint32(14, crc, true);
      head.setUint32(18, data.length, true);
      head.setUint32(22, data.length, true);
      head.setUint16(26, name.length, true);
      head.setUint16(28, 0, true);
      parts.push(head.buffer, name, data);
      const dir = new DataView(new ArrayBuffer(46));
      dir.setUint32(0, 0x02014b50, true);
      dir.setUint16(4, 20, true);
      dir.setUint16(6, 20, true);
      dir.setUint16(8, 0x0800, true);
      dir.setUint16(14, 0x21, true);
      dir.setUint32(16, crc, true);
      dir.setUint32(20, data.length, true);
      dir.setUint32(24, data.length, true);
      dir.setUint16(28, name.length, true);
      dir.setUint32(42, offset, true);
      central.push(dir.buffer, name);
      offset += 30 + name.length + data.length;
    }
    const dirSize = central.reduce((n, b) => n + b.byteLength, 0);
    const end = new DataView(new ArrayBuffer(22));
    end.setUint32(0, 0x06054b50, true);
    end.setUint16(8, entries.length, true);
    end.setUint16(10, entries.length, true);
    end.setUint32(12, dirSize, true);
    end.setUint32(16, offset, true);
    return new Blob([...parts, ...central, end.buffer], { type: "application/zip" });
  }

  /** The files of <input webkitdirectory> → ``{name, entries}`` (name: the chosen folder). */
  function fromPicked(files) {
    const entries = files.map((f) => ({ path: f.webkitRelativePath || f.name, file: f }))
      .filter((e) => !skipped(e.path));
    const name = (entries[0] && entries[0].path.split("/")[0]) || "";
    return { name, entries };
  }

  function readAll(reader) {  // readEntries answers in batches until an empty one
    return new Promise((resolve, reject) => {
      const out = [];
      const next = () => reader.readEntries((batch) => {
        if (!batch.length) resolve(out); else { out.push(...batch); next(); }
      }, reject);
      next();
    });
  }

  async function walk(entry, out) {
    if (entry.isFile) {
      const file = await new Promise((resolve, reject) => entry.file(resolve, reject));
      out.push({ path: entry.fullPath.replace(/^\/+/, ""), file });
    } else if (entry.isDirectory) {
      for (const child of await readAll(entry.createReader())) await walk(child, out);
    }
  }

  /** A drop's folder → ``{name, entries}``, or null when no folder was dropped. */
  async function fromDrop(dataTransfer) {
    const items = Array.from(dataTransfer.items || []);
    const dirs = items.map((i) => i.webkitGetAsEntry && i.webkitGetAsEntry()).filter((e) => e && e.isDirectory);
    if (!dirs.length) return null;
    const out = [];
    await walk(dirs[0], out);
    return { name: dirs[0].name, entries: out.filter((e) => !skipped(e.path)) };
  }

  return { pack, fromPicked, fromDrop, crc32 };
})();
