"""Writing the converters' output files by the rules of phonemenet/core/output.h.

What happens to `path`, decided before anything is written (check_output):
  - a new name or a regular file: written complete or not at all: a temporary file created in the
    same folder with an unpredictable name (os.open with O_CREAT | O_EXCL | O_NOFOLLOW, so a link or
    file planted there is never followed or reused), fsync, os.replace, fsync of the folder;
  - a FIFO or a character device (/dev/null, /dev/stdout, a pipe from `>(...)`): written into
    directly, never replaced by a regular file;
  - a folder, a block device or a socket: OutputError naming the path, nothing written;
  - a symbolic link: followed when the user named it (follow=True): the file it points to is what gets
    written, by the rules above (a dangling link only into a folder that exists); a link found inside
    an output folder the program fills (follow=False) is replaced as a name, its target left alone.

Errors are OutputError, whose str() is one line naming the path.
"""
import os
import secrets
import stat

FILE, STREAM = "file", "stream"


class OutputError(OSError):
    """An output path that cannot be written; str() is one line naming it."""

    def __str__(self):
        return self.args[0] if self.args else "output error"


def _follow_links(path):
    p = path
    for _ in range(40):
        try:
            if not stat.S_ISLNK(os.lstat(p).st_mode):
                return p
        except FileNotFoundError:
            return p
        to = os.readlink(p)
        p = to if os.path.isabs(to) else os.path.join(os.path.dirname(p), to)
    raise OutputError("%s: too many levels of symbolic links" % path)


def check_output(path, follow=True):
    """(kind, target): FILE or STREAM and the path that gets written; OutputError for what is refused."""
    if not path:
        raise OutputError("the output path is empty")
    target = path
    try:
        if stat.S_ISLNK(os.lstat(path).st_mode):
            if not follow:
                return FILE, path
            target = _follow_links(path)
    except FileNotFoundError:
        pass
    shown = path if target == path else "%s (-> %s)" % (path, target)
    try:
        st = os.stat(target)
    except FileNotFoundError:
        parent = os.path.dirname(target)
        if parent and os.path.exists(parent) and not os.path.isdir(parent):
            raise OutputError("%s: %s is not a folder" % (path, parent))
        if target != path and parent and not os.path.isdir(parent):
            raise OutputError("%s: is a symbolic link to %s, whose folder %s does not exist" % (path, target, parent))
        return FILE, target
    except OSError as e:
        raise OutputError("%s: cannot use it as an output: %s" % (path, e.strerror or e))
    mode = st.st_mode
    if stat.S_ISREG(mode):
        return FILE, target
    if stat.S_ISFIFO(mode) or stat.S_ISCHR(mode):
        return STREAM, target
    if stat.S_ISDIR(mode):
        raise OutputError("%s: is a folder; give a file name" % shown)
    if stat.S_ISBLK(mode):
        raise OutputError("%s: is a block device; refusing to write to it" % shown)
    if stat.S_ISSOCK(mode):
        raise OutputError("%s: is a socket; give a file name" % shown)
    raise OutputError("%s: is not a regular file; give a file name" % shown)


def _write_all(fd, data, shown):
    view = memoryview(data)
    done = 0
    while done < len(view):
        try:
            done += os.write(fd, view[done:])
        except InterruptedError:
            continue
        except OSError as e:
            raise OutputError("%s: write failed after %d of %d bytes: %s" % (shown, done, len(view), e.strerror))


def write_output(path, data, follow=True):
    """Writes the bytes `data` to `path` by the rules above (check_output first)."""
    kind, target = check_output(path, follow)
    shown = path if target == path else "%s (-> %s)" % (path, target)
    if kind == STREAM:
        try:
            fd = os.open(target, os.O_WRONLY | os.O_NOCTTY | os.O_CLOEXEC)
        except OSError as e:
            raise OutputError("%s: cannot open for writing: %s" % (shown, e.strerror))
        try:
            _write_all(fd, data, shown)
        finally:
            os.close(fd)
        return target
    folder = os.path.dirname(target) or "."
    base = os.path.basename(target)
    for _ in range(100):
        tmp = os.path.join(folder, ".%s.partial-%s" % (base, secrets.token_hex(8)))
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
            break
        except FileExistsError:
            continue
        except OSError as e:
            raise OutputError("%s: cannot create a temporary file in %s: %s" % (shown, folder, e.strerror))
    else:
        raise OutputError("%s: cannot create a temporary file in %s" % (shown, folder))
    try:
        try:
            _write_all(fd, data, shown)
            os.fsync(fd)
        finally:
            os.close(fd)
        try:
            os.replace(tmp, target)
        except OSError as e:
            raise OutputError("%s: cannot move the finished file into place: %s" % (shown, e.strerror))
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:
        dfd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return target
